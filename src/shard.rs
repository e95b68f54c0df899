//! Shards: a deterministic slice of a fixed list of work (every `n`-th item
//! from `i`), so that the slices of one list, run anywhere and merged, hold
//! every item exactly once. Used by `semloc eval --shard` (its grid's cells)
//! and `semloc batch --shard` (a manifest's recordings), which also takes
//! the shard from a Slurm job array's or a Kubernetes Indexed Job's
//! environment.

/// A shard setting that does not make sense.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{what}: {message}")]
pub struct ShardError {
    /// The flag or variable.
    pub what: String,
    pub message: String,
}

/// Every `count`-th item from `index` (`index < count`).
pub fn slice<T>(items: Vec<T>, index: usize, count: usize) -> Vec<T> {
    items.into_iter().enumerate().filter(|(k, _)| k % count.max(1) == index).map(|(_, t)| t).collect()
}

/// `I/N` as given to `--shard` (0-based, `I < N`).
pub fn parse(s: &str) -> Result<(usize, usize), ShardError> {
    let bad = || ShardError { what: format!("--shard {s:?}"), message: "expected I/N with 0 <= I < N".into() };
    let (i, n) = s.split_once('/').ok_or_else(bad)?;
    let (i, n): (usize, usize) = (i.trim().parse().map_err(|_| bad())?, n.trim().parse().map_err(|_| bad())?);
    if n == 0 || i >= n { Err(bad()) } else { Ok((i, n)) }
}

/// The shard a scheduler's job array gives this process, from its
/// environment (`var` looks a variable up):
/// - Slurm job arrays: `SLURM_ARRAY_TASK_ID` - `SLURM_ARRAY_TASK_MIN` of `SLURM_ARRAY_TASK_COUNT`
///   (an array `--array=0-3` or `1-4` alike; the indices must be consecutive);
/// - Kubernetes Indexed Jobs: `JOB_COMPLETION_INDEX` of `SEMLOC_SHARD_COUNT`
///   (Kubernetes does not put the completions count into the environment:
///   the Job sets it beside `completions`, see docs/batch.md).
///
/// `None` when neither is set.
pub fn from_env(var: impl Fn(&str) -> Option<String>) -> Result<Option<(usize, usize)>, ShardError> {
    let number = |name: &str| -> Result<Option<usize>, ShardError> {
        var(name)
            .map(|v| {
                v.trim()
                    .parse::<usize>()
                    .map_err(|_| ShardError { what: name.into(), message: format!("{v:?} is not a count") })
            })
            .transpose()
    };
    let check = |what: &str, i: usize, n: usize| {
        if n == 0 || i >= n {
            Err(ShardError { what: what.into(), message: format!("index {i} is not below the count {n}") })
        } else {
            Ok(Some((i, n)))
        }
    };
    if let Some(id) = number("SLURM_ARRAY_TASK_ID")? {
        let count = number("SLURM_ARRAY_TASK_COUNT")?.ok_or_else(|| ShardError {
            what: "SLURM_ARRAY_TASK_ID".into(),
            message: "set without SLURM_ARRAY_TASK_COUNT (is this a job array?)".into(),
        })?;
        let min = number("SLURM_ARRAY_TASK_MIN")?.unwrap_or(0);
        let index = id.checked_sub(min).ok_or_else(|| ShardError {
            what: "SLURM_ARRAY_TASK_ID".into(),
            message: format!("{id} is below SLURM_ARRAY_TASK_MIN {min}"),
        })?;
        return check("the Slurm array", index, count);
    }
    if let Some(index) = number("JOB_COMPLETION_INDEX")? {
        let count = number("SEMLOC_SHARD_COUNT")?.ok_or_else(|| ShardError {
            what: "JOB_COMPLETION_INDEX".into(),
            message: "set without SEMLOC_SHARD_COUNT (set it to the Job's completions)".into(),
        })?;
        return check("the Kubernetes Indexed Job", index, count);
    }
    Ok(None)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_come_from_the_flag_slurm_or_kubernetes_and_cover_everything_once() {
        assert_eq!(parse("1/4").unwrap(), (1, 4));
        assert!(parse("4/4").is_err() && parse("x").is_err() && parse("0/0").is_err());
        let env = |pairs: &'static [(&'static str, &'static str)]| {
            move |k: &str| pairs.iter().find(|(n, _)| *n == k).map(|(_, v)| v.to_string())
        };
        assert_eq!(from_env(env(&[])).unwrap(), None);
        assert_eq!(
            from_env(env(&[
                ("SLURM_ARRAY_TASK_ID", "3"),
                ("SLURM_ARRAY_TASK_COUNT", "4"),
                ("SLURM_ARRAY_TASK_MIN", "1")
            ]))
            .unwrap(),
            Some((2, 4))
        );
        assert_eq!(
            from_env(env(&[("SLURM_ARRAY_TASK_ID", "0"), ("SLURM_ARRAY_TASK_COUNT", "2")])).unwrap(),
            Some((0, 2))
        );
        assert!(from_env(env(&[("SLURM_ARRAY_TASK_ID", "0")])).is_err());
        assert!(from_env(env(&[("SLURM_ARRAY_TASK_ID", "5"), ("SLURM_ARRAY_TASK_COUNT", "4")])).is_err());
        assert_eq!(from_env(env(&[("JOB_COMPLETION_INDEX", "1"), ("SEMLOC_SHARD_COUNT", "3")])).unwrap(), Some((1, 3)));
        assert!(
            from_env(env(&[("JOB_COMPLETION_INDEX", "1")])).unwrap_err().to_string().contains("SEMLOC_SHARD_COUNT")
        );
        let all: Vec<usize> = (0..3).flat_map(|i| slice((0..10).collect(), i, 3)).collect();
        let mut sorted = all.clone();
        sorted.sort();
        assert_eq!(sorted, (0..10).collect::<Vec<_>>());
    }
}

//! Convergence and divergence against ground truth (beyond the paper, which
//! reports errors only): a replay has *converged* at the first frame of a run
//! of `converge_frames` consecutive frames with position error below
//! `converge_m`; after that it has *diverged* at the first frame of a run of
//! `diverge_frames` consecutive frames with position error above `diverge_m`,
//! and must converge again before it can diverge again. Frames without
//! ground truth neither extend nor break a run. Both events name the first
//! frame of their run, so a user scrubbing the timeline lands on it.
//!
//! Defaults: converged = under 1 m for 10 frames (the convergence criterion of
//! the global-localization issue); diverged = over 2 m for 3 frames (twice
//! the convergence radius, and a few frames so one bad update is not a
//! divergence).

/// Thresholds of the detector.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DivergenceParams {
    pub converge_m: f64,
    pub converge_frames: u32,
    pub diverge_m: f64,
    pub diverge_frames: u32,
}

impl Default for DivergenceParams {
    fn default() -> Self {
        Self { converge_m: 1.0, converge_frames: 10, diverge_m: 2.0, diverge_frames: 3 }
    }
}

/// A change of state, named by the first frame of the run that caused it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Transition {
    Converged { frame: u64, t_ns: i64 },
    Diverged { frame: u64, t_ns: i64, position_error_m: f64 },
}

/// The detector's state over a replay.
#[derive(Clone, Debug)]
pub struct DivergenceDetector {
    params: DivergenceParams,
    converged: bool,
    /// First frame, its time and error, and the length of the current run.
    run: Option<(u64, i64, f64, u32)>,
    transitions: Vec<Transition>,
}

impl DivergenceDetector {
    pub fn new(params: DivergenceParams) -> Self {
        Self { params, converged: false, run: None, transitions: Vec::new() }
    }

    pub fn params(&self) -> &DivergenceParams {
        &self.params
    }

    /// True while converged (after a convergence and no divergence since).
    pub fn is_converged(&self) -> bool {
        self.converged
    }

    /// Every transition so far.
    pub fn transitions(&self) -> &[Transition] {
        &self.transitions
    }

    /// The first convergence, if any.
    pub fn first_convergence(&self) -> Option<(u64, i64)> {
        self.transitions.iter().find_map(|t| match t {
            Transition::Converged { frame, t_ns } => Some((*frame, *t_ns)),
            Transition::Diverged { .. } => None,
        })
    }

    /// The first frame of every divergence.
    pub fn divergence_frames(&self) -> Vec<u64> {
        self.transitions
            .iter()
            .filter_map(|t| match t {
                Transition::Diverged { frame, .. } => Some(*frame),
                Transition::Converged { .. } => None,
            })
            .collect()
    }

    /// Feeds one frame's position error (m), in frame order; returns the transition it completes.
    pub fn observe(&mut self, frame: u64, t_ns: i64, position_error_m: Option<f64>) -> Option<Transition> {
        let e = position_error_m?;
        let p = self.params;
        let counts = if self.converged { e > p.diverge_m } else { e < p.converge_m };
        if !counts {
            self.run = None;
            return None;
        }
        let (first, t_first, e_first, n) = self.run.map_or((frame, t_ns, e, 1), |(f, t, e0, n)| (f, t, e0, n + 1));
        self.run = Some((first, t_first, e_first, n));
        let needed = if self.converged { p.diverge_frames } else { p.converge_frames };
        if n < needed.max(1) {
            return None;
        }
        self.run = None;
        let transition = if self.converged {
            Transition::Diverged { frame: first, t_ns: t_first, position_error_m: e_first }
        } else {
            Transition::Converged { frame: first, t_ns: t_first }
        };
        self.converged = !self.converged;
        self.transitions.push(transition);
        Some(transition)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn feed(d: &mut DivergenceDetector, errors: &[Option<f64>]) -> Vec<Transition> {
        errors.iter().enumerate().filter_map(|(k, e)| d.observe(k as u64 + 1, k as i64 * 10, *e)).collect()
    }

    #[test]
    fn converges_at_the_first_frame_of_a_good_run_and_diverges_at_the_first_bad_one() {
        let p = DivergenceParams { converge_m: 1.0, converge_frames: 3, diverge_m: 2.0, diverge_frames: 2 };
        let mut d = DivergenceDetector::new(p);
        let errors = [5.0, 0.5, 0.5, 3.0, 0.9, 0.2, 0.3, 0.4, 2.5, 1.0, 2.5, 2.6, 9.0, 0.1];
        let t = feed(&mut d, &errors.map(Some));
        assert_eq!(
            t,
            vec![
                Transition::Converged { frame: 5, t_ns: 40 },
                Transition::Diverged { frame: 11, t_ns: 100, position_error_m: 2.5 }
            ]
        );
        assert!(!d.is_converged());
        assert_eq!(d.first_convergence(), Some((5, 40)));
        assert_eq!(d.divergence_frames(), vec![11]);
    }

    #[test]
    fn frames_without_ground_truth_neither_extend_nor_break_a_run() {
        let mut d = DivergenceDetector::new(DivergenceParams { converge_frames: 3, ..DivergenceParams::default() });
        let t = feed(&mut d, &[Some(0.1), None, Some(0.1), None, None, Some(0.1)]);
        assert_eq!(t, vec![Transition::Converged { frame: 1, t_ns: 0 }]);
        let mut d = DivergenceDetector::new(DivergenceParams::default());
        assert!(feed(&mut d, &[None; 20]).is_empty());
        assert_eq!(d.first_convergence(), None);
    }
}

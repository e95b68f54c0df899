//! A small, bounds-checked CDR (XCDR1, as ROS 2 writes it) deserializer for
//! serde: every length is checked against the bytes that remain before
//! anything is allocated, so a damaged or hostile message cannot make it
//! allocate more than the message's own size. (The `cdr` crate, used here
//! for writing, allocates a string's claimed length before checking it.)
//!
//! Layout: a 4-byte encapsulation header (`00 01` little-endian, `00 00`
//! big-endian, then two option bytes); primitives aligned to their size
//! relative to the first byte after the header; strings as a `u32` length
//! counting the terminating NUL, then the bytes; sequences as a `u32` count,
//! then the elements; fixed arrays as their elements.

use serde::de::{self, DeserializeSeed, IntoDeserializer, SeqAccess, Visitor};

/// A decoding error with the byte offset (after the header) where it happened.
#[derive(Debug)]
pub struct CdrError(String);

impl std::fmt::Display for CdrError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for CdrError {}

impl de::Error for CdrError {
    fn custom<T: std::fmt::Display>(msg: T) -> Self {
        CdrError(msg.to_string())
    }
}

/// Decodes one message, encapsulation header included; trailing bytes
/// beyond the alignment padding of the last field are an error.
pub fn from_bytes<'de, T: de::Deserialize<'de>>(data: &'de [u8]) -> Result<T, CdrError> {
    let (value, rest) = decode_start::<T>(data)?;
    if rest > 7 {
        return Err(CdrError(format!("{rest} bytes left over after the message (wrong message type?)")));
    }
    Ok(value)
}

/// Decodes the first fields of a message (`T` is a prefix of its type);
/// the rest is not read.
pub fn prefix_from_bytes<'de, T: de::Deserialize<'de>>(data: &'de [u8]) -> Result<T, CdrError> {
    decode_start::<T>(data).map(|(value, _)| value)
}

/// `T` from the start of a message, and how many bytes are left after it.
fn decode_start<'de, T: de::Deserialize<'de>>(data: &'de [u8]) -> Result<(T, usize), CdrError> {
    if data.len() < 4 {
        return Err(CdrError(format!("{} bytes: too short for a CDR encapsulation header", data.len())));
    }
    let little = match (data[0], data[1]) {
        (0, 1) | (0, 3) => true,
        (0, 0) | (0, 2) => false,
        (a, b) => return Err(CdrError(format!("unknown CDR encapsulation {a:#04x} {b:#04x}"))),
    };
    let mut reader = Reader { data: &data[4..], pos: 0, little };
    let value = T::deserialize(&mut reader)?;
    Ok((value, reader.data.len() - reader.pos))
}

struct Reader<'de> {
    data: &'de [u8],
    pos: usize,
    little: bool,
}

impl<'de> Reader<'de> {
    fn remaining(&self) -> usize {
        self.data.len() - self.pos
    }

    fn take(&mut self, n: usize) -> Result<&'de [u8], CdrError> {
        if n > self.remaining() {
            return Err(CdrError(format!("needs {n} bytes at offset {}, only {} left", self.pos, self.remaining())));
        }
        let s = &self.data[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    fn align(&mut self, n: usize) -> Result<(), CdrError> {
        let pad = (n - self.pos % n) % n;
        self.take(pad).map(|_| ())
    }

    fn fixed<const N: usize>(&mut self) -> Result<[u8; N], CdrError> {
        self.align(N)?;
        let mut b: [u8; N] = self.take(N)?.try_into().expect("took N bytes");
        if self.little != cfg!(target_endian = "little") {
            b.reverse();
        }
        Ok(b)
    }

    fn u32(&mut self) -> Result<u32, CdrError> {
        Ok(u32::from_ne_bytes(self.fixed::<4>()?))
    }

    /// A sequence or string length, checked against what remains (each
    /// element takes at least `min_size` bytes).
    fn length(&mut self, min_size: usize) -> Result<usize, CdrError> {
        let n = self.u32()? as usize;
        if n.saturating_mul(min_size) > self.remaining() {
            return Err(CdrError(format!(
                "length {n} at offset {} exceeds the {} bytes left",
                self.pos - 4,
                self.remaining()
            )));
        }
        Ok(n)
    }
}

macro_rules! primitive {
    ($method:ident, $visit:ident, $ty:ty, $n:literal) => {
        fn $method<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, CdrError> {
            visitor.$visit(<$ty>::from_ne_bytes(self.fixed::<$n>()?))
        }
    };
}

impl<'de> de::Deserializer<'de> for &mut Reader<'de> {
    type Error = CdrError;

    primitive!(deserialize_i8, visit_i8, i8, 1);
    primitive!(deserialize_u8, visit_u8, u8, 1);
    primitive!(deserialize_i16, visit_i16, i16, 2);
    primitive!(deserialize_u16, visit_u16, u16, 2);
    primitive!(deserialize_i32, visit_i32, i32, 4);
    primitive!(deserialize_u32, visit_u32, u32, 4);
    primitive!(deserialize_i64, visit_i64, i64, 8);
    primitive!(deserialize_u64, visit_u64, u64, 8);
    primitive!(deserialize_f32, visit_f32, f32, 4);
    primitive!(deserialize_f64, visit_f64, f64, 8);

    fn deserialize_bool<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, CdrError> {
        match self.take(1)?[0] {
            0 => visitor.visit_bool(false),
            1 => visitor.visit_bool(true),
            b => Err(CdrError(format!("invalid bool byte {b}"))),
        }
    }

    fn deserialize_string<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, CdrError> {
        let n = self.length(1)?;
        let bytes = self.take(n)?;
        let text = match bytes.split_last() {
            Some((0, s)) => s,
            Some(_) => return Err(CdrError("string without its terminating NUL".into())),
            None => bytes, // some writers send length 0 for an empty string
        };
        let s = std::str::from_utf8(text).map_err(|e| CdrError(format!("string is not UTF-8: {e}")))?;
        visitor.visit_borrowed_str(s)
    }

    fn deserialize_str<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, CdrError> {
        self.deserialize_string(visitor)
    }

    fn deserialize_seq<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, CdrError> {
        let n = self.length(1)?;
        visitor.visit_seq(Elements { reader: self, left: n })
    }

    fn deserialize_tuple<V: Visitor<'de>>(self, len: usize, visitor: V) -> Result<V::Value, CdrError> {
        visitor.visit_seq(Elements { reader: self, left: len })
    }

    fn deserialize_tuple_struct<V: Visitor<'de>>(
        self,
        _: &'static str,
        len: usize,
        visitor: V,
    ) -> Result<V::Value, CdrError> {
        self.deserialize_tuple(len, visitor)
    }

    fn deserialize_struct<V: Visitor<'de>>(
        self,
        _: &'static str,
        fields: &'static [&'static str],
        visitor: V,
    ) -> Result<V::Value, CdrError> {
        self.deserialize_tuple(fields.len(), visitor)
    }

    fn deserialize_newtype_struct<V: Visitor<'de>>(self, _: &'static str, visitor: V) -> Result<V::Value, CdrError> {
        visitor.visit_newtype_struct(self)
    }

    fn deserialize_enum<V: Visitor<'de>>(
        self,
        _: &'static str,
        _: &'static [&'static str],
        visitor: V,
    ) -> Result<V::Value, CdrError> {
        let index = self.u32()?;
        visitor.visit_enum(index.into_deserializer())
    }

    fn deserialize_any<V: Visitor<'de>>(self, _: V) -> Result<V::Value, CdrError> {
        Err(CdrError("CDR is not self-describing: the type must say what to read".into()))
    }

    serde::forward_to_deserialize_any! { char bytes byte_buf option unit unit_struct map identifier ignored_any i128 u128 }
}

struct Elements<'a, 'de> {
    reader: &'a mut Reader<'de>,
    left: usize,
}

impl<'de> SeqAccess<'de> for Elements<'_, 'de> {
    type Error = CdrError;

    fn next_element_seed<T: DeserializeSeed<'de>>(&mut self, seed: T) -> Result<Option<T::Value>, CdrError> {
        if self.left == 0 {
            return Ok(None);
        }
        self.left -= 1;
        seed.deserialize(&mut *self.reader).map(Some)
    }

    fn size_hint(&self) -> Option<usize> {
        Some(self.left)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::ros2;

    fn sample_imu() -> ros2::Imu {
        ros2::Imu {
            header: ros2::Header { stamp: ros2::Time { sec: 12, nanosec: 345 }, frame_id: "base_link".into() },
            orientation: ros2::Quaternion { x: 0.0, y: 0.0, z: 0.1, w: 0.99 },
            orientation_covariance: [1.0; 9],
            angular_velocity: ros2::Vector3 { x: 0.1, y: 0.2, z: 0.3 },
            angular_velocity_covariance: [2.0; 9],
            linear_acceleration: ros2::Vector3 { x: 1.0, y: 2.0, z: 9.8 },
            linear_acceleration_covariance: [3.0; 9],
        }
    }

    #[test]
    fn reads_what_the_cdr_crate_writes_in_both_byte_orders() {
        let m = sample_imu();
        let le = cdr::serialize::<_, _, cdr::CdrLe>(&m, cdr::Infinite).unwrap();
        let be = cdr::serialize::<_, _, cdr::CdrBe>(&m, cdr::Infinite).unwrap();
        assert_eq!(from_bytes::<ros2::Imu>(&le).unwrap(), m);
        assert_eq!(from_bytes::<ros2::Imu>(&be).unwrap(), m);
        let js = ros2::JointState {
            header: m.header.clone(),
            name: vec!["a".into(), "".into(), "wheel".into()],
            position: vec![1.0, 2.0],
            velocity: vec![],
            effort: vec![0.5],
        };
        let bytes = cdr::serialize::<_, _, cdr::CdrLe>(&js, cdr::Infinite).unwrap();
        assert_eq!(from_bytes::<ros2::JointState>(&bytes).unwrap(), js);
    }

    #[test]
    fn hostile_lengths_and_truncation_are_errors_without_allocating() {
        let m = sample_imu();
        let mut bytes = cdr::serialize::<_, _, cdr::CdrLe>(&m, cdr::Infinite).unwrap();
        // frame_id's length sits right after the 8-byte stamp.
        bytes[4 + 8..4 + 12].copy_from_slice(&u32::MAX.to_le_bytes());
        let e = from_bytes::<ros2::Imu>(&bytes).unwrap_err().to_string();
        assert!(e.contains("length 4294967295") && e.contains("exceeds"), "{e}");
        let good = cdr::serialize::<_, _, cdr::CdrLe>(&m, cdr::Infinite).unwrap();
        for cut in [0, 3, 10, good.len() / 2, good.len() - 1] {
            assert!(from_bytes::<ros2::Imu>(&good[..cut]).is_err(), "cut at {cut}");
        }
        // A longer message read as a shorter type leaves bytes over.
        let e = from_bytes::<ros2::Header>(&good).unwrap_err().to_string();
        assert!(e.contains("left over"), "{e}");
        assert!(from_bytes::<ros2::Imu>(&[7, 7, 0, 0, 1, 2]).unwrap_err().to_string().contains("encapsulation"));
    }
}

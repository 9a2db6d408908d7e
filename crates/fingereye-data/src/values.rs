//! Typed element buffers and frames.

use std::collections::BTreeMap;

use crate::spec::Dtype;

/// Typed elements of one array: one frame's, or several frames' concatenated (row-major).
#[derive(Debug, Clone, PartialEq)]
pub enum Values {
    /// u8 elements.
    U8(Vec<u8>),
    /// u16 elements.
    U16(Vec<u16>),
    /// i64 elements.
    I64(Vec<i64>),
    /// f32 elements.
    F32(Vec<f32>),
    /// f64 elements.
    F64(Vec<f64>),
}

macro_rules! impl_from_vec {
    ($($t:ty => $v:ident),*) => {$(
        impl From<Vec<$t>> for Values {
            fn from(v: Vec<$t>) -> Self {
                Values::$v(v)
            }
        }
    )*};
}
impl_from_vec!(u8 => U8, u16 => U16, i64 => I64, f32 => F32, f64 => F64);

impl Values {
    /// An empty buffer of `dtype`.
    pub fn empty(dtype: Dtype) -> Self {
        match dtype {
            Dtype::U8 => Values::U8(Vec::new()),
            Dtype::U16 => Values::U16(Vec::new()),
            Dtype::I64 => Values::I64(Vec::new()),
            Dtype::F32 => Values::F32(Vec::new()),
            Dtype::F64 => Values::F64(Vec::new()),
        }
    }

    /// Element type.
    pub fn dtype(&self) -> Dtype {
        match self {
            Values::U8(_) => Dtype::U8,
            Values::U16(_) => Dtype::U16,
            Values::I64(_) => Dtype::I64,
            Values::F32(_) => Dtype::F32,
            Values::F64(_) => Dtype::F64,
        }
    }

    /// Number of elements.
    pub fn len(&self) -> usize {
        match self {
            Values::U8(v) => v.len(),
            Values::U16(v) => v.len(),
            Values::I64(v) => v.len(),
            Values::F32(v) => v.len(),
            Values::F64(v) => v.len(),
        }
    }

    /// Whether there are no elements.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Little-endian bytes of every element (what "bit-identical" compares).
    pub fn to_le_bytes(&self) -> Vec<u8> {
        match self {
            Values::U8(v) => v.clone(),
            Values::U16(v) => v.iter().flat_map(|x| x.to_le_bytes()).collect(),
            Values::I64(v) => v.iter().flat_map(|x| x.to_le_bytes()).collect(),
            Values::F32(v) => v.iter().flat_map(|x| x.to_le_bytes()).collect(),
            Values::F64(v) => v.iter().flat_map(|x| x.to_le_bytes()).collect(),
        }
    }

    /// Appends `other` (same dtype; checked by the caller). Returns false on a dtype mismatch.
    pub(crate) fn extend_from(&mut self, other: &Values) -> bool {
        match (self, other) {
            (Values::U8(a), Values::U8(b)) => a.extend_from_slice(b),
            (Values::U16(a), Values::U16(b)) => a.extend_from_slice(b),
            (Values::I64(a), Values::I64(b)) => a.extend_from_slice(b),
            (Values::F32(a), Values::F32(b)) => a.extend_from_slice(b),
            (Values::F64(a), Values::F64(b)) => a.extend_from_slice(b),
            _ => return false,
        }
        true
    }

    pub(crate) fn clear(&mut self) {
        match self {
            Values::U8(v) => v.clear(),
            Values::U16(v) => v.clear(),
            Values::I64(v) => v.clear(),
            Values::F32(v) => v.clear(),
            Values::F64(v) => v.clear(),
        }
    }
}

/// A block of frames read back: `shape` is `[frames, per-frame shape...]`.
#[derive(Debug, Clone, PartialEq)]
pub struct ArrayData {
    /// Shape, frames first.
    pub shape: Vec<u64>,
    /// Elements, row-major.
    pub values: Values,
}

/// One recorded time step: its monotonic timestamp and one value per array key of the spec.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Frame {
    /// Monotonic timestamp (ns); must increase strictly within an episode.
    pub timestamp_ns: i64,
    /// Values by array key (every key of the spec, nothing else).
    pub values: BTreeMap<String, Values>,
}

impl Frame {
    /// A frame at `timestamp_ns` with no values yet.
    pub fn new(timestamp_ns: i64) -> Self {
        Self {
            timestamp_ns,
            values: BTreeMap::new(),
        }
    }

    /// Adds (or replaces) the value of `key`, builder style.
    pub fn with(mut self, key: impl Into<String>, values: impl Into<Values>) -> Self {
        self.values.insert(key.into(), values.into());
        self
    }

    /// Adds (or replaces) the value of `key`.
    pub fn insert(&mut self, key: impl Into<String>, values: impl Into<Values>) {
        self.values.insert(key.into(), values.into());
    }
}

//! The crate's error type: every message names the offending field and its value, so a user can fix
//! a bad layout or family file without reading the code.

use std::io;
use std::path::PathBuf;

/// Everything that can go wrong while loading tag families and layouts or rendering tag plates.
#[derive(Debug, thiserror::Error)]
pub enum TagError {
    /// A TOML or JSON document could not be parsed or had a wrongly typed field.
    #[error("cannot parse {what}: {source}")]
    Parse {
        /// What was being parsed (e.g. "layout TOML").
        what: &'static str,
        /// The TOML or JSON parser's error (it names the line, column and field).
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// A field holds a value that breaks a rule.
    #[error("invalid {field} = {value}: {rule}")]
    Invalid {
        /// The field, with its index where it is in a list (e.g. `tags[3].x_mm`).
        field: String,
        /// The offending value as written.
        value: String,
        /// The rule the value breaks.
        rule: &'static str,
    },
    /// A value that must be unique occurs twice.
    #[error("invalid {field} = {value}: duplicate of {first}")]
    Duplicate {
        /// The field holding the second occurrence (e.g. `tags[4].id`).
        field: String,
        /// The repeated value.
        value: String,
        /// The field holding the first occurrence.
        first: String,
    },
    /// A tag id that the family has no code for.
    #[error("invalid {field} = {id}: family {family} has only {count} codes, so ids must be below {count}")]
    IdOutOfRange {
        /// The field holding the id (e.g. `tags[4].id`).
        field: String,
        /// The id.
        id: u32,
        /// The family's name.
        family: String,
        /// How many codes the family has.
        count: usize,
    },
    /// A layout written for one family used with another.
    #[error("invalid family = {layout:?}: the layout is used with tag family {family:?}")]
    FamilyMismatch {
        /// The family the layout names.
        layout: String,
        /// The family it is used with.
        family: String,
    },
    /// Two tags of a layout overlap.
    #[error(
        "tags with ids {a} and {b} overlap: their centres are {distance_mm} mm apart, less than the tag size {min_mm} mm"
    )]
    Overlap {
        /// The id of the first tag.
        a: u32,
        /// The id of the second tag.
        b: u32,
        /// The distance between their centres, in mm (as in the layout file).
        distance_mm: f64,
        /// The smallest allowed distance (the tag size), in mm.
        min_mm: f64,
    },
    /// Two markers of a keyline layout whose dots and rings overlap.
    #[error(
        "markers[{a}] and markers[{b}] overlap: their centres are {distance_mm} mm apart, less than a marker's outer diameter {min_mm} mm"
    )]
    MarkerOverlap {
        /// The index of the first marker.
        a: usize,
        /// The index of the second marker.
        b: usize,
        /// The distance between their centres, in mm (as in the layout file).
        distance_mm: f64,
        /// The smallest allowed distance (dot and ring on each side), in mm.
        min_mm: f64,
    },
    /// A tag family name that is not built in.
    #[error(
        "unknown tag family {name:?} (known: {known}; others can be loaded from a JSON code table)"
    )]
    UnknownFamily {
        /// The name asked for.
        name: String,
        /// The built-in names, comma-separated.
        known: String,
    },
    /// A file could not be read.
    #[error("cannot read {}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        #[source]
        source: io::Error,
    },
    /// An error in the contents of a named file.
    #[error("{}: {source}", path.display())]
    InFile {
        /// The file.
        path: PathBuf,
        /// What was wrong with its contents.
        #[source]
        source: Box<TagError>,
    },
}

/// Reads the TOML file at `path` and parses it with `parse`; a parse error is wrapped with the file's
/// name.
pub(crate) fn parse_file<T>(
    path: &std::path::Path,
    parse: impl FnOnce(&str) -> Result<T, TagError>,
) -> Result<T, TagError> {
    let s = std::fs::read_to_string(path).map_err(|source| TagError::Io {
        path: path.to_owned(),
        source,
    })?;
    parse(&s).map_err(|e| TagError::InFile {
        path: path.to_owned(),
        source: Box::new(e),
    })
}

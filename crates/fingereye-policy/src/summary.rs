//! Cached backbone summaries in a dataset: which backbone made them.
//!
//! The summary cache stores each camera's summaries at `obs/<camera>/summary` ((N, D) float32) with the
//! backbone file's sha256 in that array's attributes (`backbone_sha256`). fingereye-data has no API for
//! array attributes yet, so this reads the zarr v3 array metadata (`data/<key>/zarr.json`) directly; switch
//! to the dataset crate's accessor when it has one.

use std::collections::BTreeMap;
use std::path::Path;

use crate::config::{GroupKind, PolicyConfig};
use crate::error::{PolicyError, Result};

/// Attribute of a summary array naming the backbone's sha256.
pub const BACKBONE_ATTR: &str = "backbone_sha256";

/// The `backbone_sha256` attribute of array `key` of the dataset at `dataset` (None when absent).
pub fn backbone_sha256(dataset: &Path, key: &str) -> Result<Option<String>> {
    let path = dataset.join("data").join(key).join("zarr.json");
    let text = std::fs::read_to_string(&path).map_err(|source| PolicyError::Io {
        path: path.clone(),
        source,
    })?;
    let v: serde_json::Value = serde_json::from_str(&text)
        .map_err(|e| PolicyError::Input(format!("{}: not JSON: {e}", path.display())))?;
    Ok(v.get("attributes")
        .and_then(|a| a.get(BACKBONE_ATTR))
        .and_then(|h| h.as_str())
        .map(str::to_string))
}

/// The backbone hash of every camera summary key the configuration reads; an error when one has none.
pub fn dataset_backbones(
    dataset: &Path,
    config: &PolicyConfig,
) -> Result<BTreeMap<String, String>> {
    let mut out = BTreeMap::new();
    for g in config.groups.iter().filter(|g| g.kind == GroupKind::Camera) {
        for i in 0..g.members.len() {
            let Some(key) = g.member_key(i) else { continue };
            let h = backbone_sha256(dataset, &key)?.ok_or_else(|| {
                PolicyError::Input(format!(
                    "group {:?}: summary array {key:?} has no {BACKBONE_ATTR:?} attribute (run the summary cache first)",
                    g.name
                ))
            })?;
            out.insert(key, h);
        }
    }
    Ok(out)
}

/// Checks that the dataset's summaries come from the backbone the checkpoint was trained on.
pub fn check_backbones(
    dataset: &BTreeMap<String, String>,
    checkpoint: &BTreeMap<String, String>,
) -> Result<()> {
    for (key, want) in checkpoint {
        match dataset.get(key) {
            Some(have) if have == want => {}
            Some(have) => {
                return Err(PolicyError::BackboneMismatch {
                    key: key.clone(),
                    dataset: have.clone(),
                    checkpoint: want.clone(),
                })
            }
            None => {
                return Err(PolicyError::Input(format!(
                    "the checkpoint was trained on {key:?}, which the dataset does not have"
                )))
            }
        }
    }
    Ok(())
}

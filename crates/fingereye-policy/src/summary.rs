//! Cached backbone summaries in a dataset: which backbone made them.
//!
//! The summary cache (`fingereye cache`) stores each camera's summaries as the derived array
//! `obs/<camera>/summary` ((N, D) float32, in the folder `data/obs/<camera>/summary`) with the backbone
//! file's sha256 in that array's attributes (`backbone_sha256`), read here through
//! [`Dataset::array_attributes`].

use std::collections::BTreeMap;

use fingereye_data::{CameraRole, Dataset, DatasetSpec, Dtype};

use crate::config::{GroupConfig, GroupKind, PolicyConfig};
use crate::error::{PolicyError, Result};

/// Attribute of a summary array naming the backbone's sha256.
pub const BACKBONE_ATTR: &str = "backbone_sha256";

/// The `backbone_sha256` attribute of array `key` of `dataset` (None when the array has no such attribute).
pub fn backbone_sha256(dataset: &Dataset, key: &str) -> Result<Option<String>> {
    let attrs = dataset.array_attributes(key)?;
    Ok(attrs
        .get(BACKBONE_ATTR)
        .and_then(|h| h.as_str())
        .map(str::to_string))
}

/// The backbone hash of every camera summary key the configuration reads; an error when one has none.
pub fn dataset_backbones(
    dataset: &Dataset,
    config: &PolicyConfig,
) -> Result<BTreeMap<String, String>> {
    let mut out = BTreeMap::new();
    for g in config.groups.iter().filter(|g| g.is_summary()) {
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

/// The observation groups of a recorded dataset: `fe` (the FingerEye cameras, tip and root, in the spec's
/// order), `wrist` (wrist cameras) and `proprio` (the float vector arrays directly below `obs/`, e.g.
/// `obs/joint_pos`, `obs/wrist_pos`); empty groups are left out. Plate deformation (`obs/<module>/delta_l`)
/// is an optional group a configuration file adds.
pub fn dataset_groups(spec: &DatasetSpec) -> Vec<GroupConfig> {
    let cams = |pred: &dyn Fn(CameraRole) -> bool| -> Vec<String> {
        spec.cameras
            .iter()
            .filter(|c| pred(c.role))
            .map(|c| c.name.clone())
            .collect()
    };
    let fe = cams(&|r| matches!(r, CameraRole::FingertipTip | CameraRole::FingertipRoot));
    let wrist = cams(&|r| r == CameraRole::Wrist);
    let proprio: Vec<(String, usize)> = spec
        .arrays
        .iter()
        .filter(|a| {
            a.key
                .strip_prefix("obs/")
                .is_some_and(|rest| !rest.is_empty() && !rest.contains('/'))
                && matches!(a.dtype, Dtype::F32 | Dtype::F64)
                && a.shape.len() == 1
        })
        .map(|a| (a.key.clone(), a.frame_len() as usize))
        .collect();
    let mut out = Vec::new();
    for (name, members) in [("fe", fe), ("wrist", wrist)] {
        if !members.is_empty() {
            out.push(GroupConfig {
                name: name.into(),
                kind: GroupKind::Camera,
                members,
                dims: vec![],
                per_member: false,
            });
        }
    }
    if !proprio.is_empty() {
        out.push(GroupConfig {
            name: "proprio".into(),
            kind: GroupKind::Vector,
            members: proprio.iter().map(|(k, _)| k.clone()).collect(),
            dims: proprio.iter().map(|&(_, d)| d).collect(),
            per_member: false,
        });
    }
    out
}

/// Adapts a preset to a dataset: the groups of [`dataset_groups`], the action width d_a from the action
/// array's shape, and the summary width D from the first camera's cached summaries (when cached; otherwise
/// D stays, and training reports the missing cache).
pub fn adapt_to_dataset(config: &mut PolicyConfig, ds: &Dataset) -> Result<()> {
    let spec = ds.spec();
    let groups = dataset_groups(spec);
    if groups.is_empty() {
        return Err(PolicyError::Input(format!(
            "the dataset {} has no cameras and no vector observations below obs/",
            ds.path().display()
        )));
    }
    let action = spec
        .arrays
        .iter()
        .find(|a| a.key == config.action_key)
        .ok_or_else(|| {
            PolicyError::Input(format!(
                "the dataset {} has no action array {:?}",
                ds.path().display(),
                config.action_key
            ))
        })?;
    config.model.action_dim = action.frame_len() as usize;
    config.groups = groups;
    read_summary_dim(config, ds)?;
    config.validate()
}

/// Sets the summary width D from the first summary group's cached array (when cached; otherwise D stays,
/// and training reports the missing cache).
pub fn read_summary_dim(config: &mut PolicyConfig, ds: &Dataset) -> Result<()> {
    let first_summary = config
        .groups
        .iter()
        .find(|g| g.is_summary())
        .and_then(|g| g.member_key(0));
    if let Some(key) = first_summary {
        if ds.array_attributes(&key).is_ok() && ds.num_frames() > 0 {
            let a = ds.read_array(&key, 0..1)?;
            config.model.summary_dim = a.shape.iter().skip(1).product::<u64>() as usize;
        }
    }
    Ok(())
}

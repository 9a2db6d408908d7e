//! The paper's observation presets (Tables 1 and 2, plus the plate-pose question it leaves open) and its
//! task-specific settings (appendix, "Task-specific policy settings"), as groups over a dataset's spec.

use std::fmt;
use std::str::FromStr;

use fingereye_data::keys;
use fingereye_data::{CameraRole, DatasetSpec};
use serde::{Deserialize, Serialize};

use crate::config::{GroupConfig, GroupKind, PolicyConfig};
use crate::error::{PolicyError, Result};

/// Which observations a policy reads; proprioception is always included.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub enum Modality {
    /// Wrist camera and proprioception.
    #[serde(rename = "W")]
    W,
    /// Wrist camera, each module's tip camera (monocular FingerEye), proprioception.
    #[serde(rename = "W+M")]
    WM,
    /// Wrist camera, each module's tip and root cameras (binocular FingerEye), proprioception: the paper's
    /// default.
    #[serde(rename = "W+FE")]
    WFE,
    /// Wrist camera, the index and thumb W+T tactile maps through the frozen backbone, proprioception.
    #[serde(rename = "W+T")]
    WT,
    /// W+FE plus one plate-pose token per sensed module (ΔL with its validity).
    #[serde(rename = "W+FE+P")]
    WFEP,
}

impl Modality {
    /// Every preset, in the order the tables list them.
    pub const ALL: [Modality; 5] = [
        Modality::W,
        Modality::WM,
        Modality::WFE,
        Modality::WT,
        Modality::WFEP,
    ];

    /// The name as the paper writes it (`W`, `W+M`, `W+FE`, `W+T`, `W+FE+P`).
    pub fn name(self) -> &'static str {
        match self {
            Modality::W => "W",
            Modality::WM => "W+M",
            Modality::WFE => "W+FE",
            Modality::WT => "W+T",
            Modality::WFEP => "W+FE+P",
        }
    }

    /// A file-name-safe form (`w`, `w-m`, `w-fe`, `w-t`, `w-fe-p`).
    pub fn slug(self) -> String {
        self.name().to_ascii_lowercase().replace('+', "-")
    }

    /// Whether the dataset needs the sensing pipeline's ΔL recorded (`sim collect --sensing`).
    pub fn needs_sensing(self) -> bool {
        self == Modality::WFEP
    }

    /// Whether the dataset needs the W+T tactile maps recorded (`sim collect --tactile`).
    pub fn needs_tactile(self) -> bool {
        self == Modality::WT
    }
}

impl fmt::Display for Modality {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Modality {
    type Err = PolicyError;
    fn from_str(s: &str) -> Result<Self> {
        let norm = s.trim().to_ascii_uppercase().replace('-', "+");
        Modality::ALL
            .into_iter()
            .find(|m| m.name() == norm)
            .ok_or_else(|| {
                PolicyError::Config(format!(
                    "unknown modality {s:?} (expected one of W, W+M, W+FE, W+T, W+FE+P)"
                ))
            })
    }
}

/// The paper's per-task policy and dataset settings (simulation rows of its task-settings table).
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct TaskSettings {
    /// Task name (`coin`, `nut`, `peg`).
    pub task: &'static str,
    /// Prediction horizon T_p.
    pub horizon: usize,
    /// Executed actions per prediction T_a.
    pub n_action_steps: usize,
    /// Training epochs.
    pub epochs: usize,
    /// Demonstrations.
    pub demos: usize,
    /// The proprioception keys: the robot state that matches the task's action space (hand joints; for
    /// nut picking also the wrist position it commands).
    pub proprio: &'static [&'static str],
}

/// The settings of `task` (`coin`, `nut` or `peg`).
pub fn task_settings(task: &str) -> Result<TaskSettings> {
    let s = match task {
        "coin" => TaskSettings {
            task: "coin",
            horizon: 16,
            n_action_steps: 16,
            epochs: 500,
            demos: 50,
            proprio: &[keys::JOINT_POS],
        },
        "nut" => TaskSettings {
            task: "nut",
            horizon: 16,
            n_action_steps: 8,
            epochs: 500,
            demos: 50,
            proprio: &[keys::JOINT_POS, keys::WRIST_POS],
        },
        "peg" => TaskSettings {
            task: "peg",
            horizon: 16,
            n_action_steps: 16,
            epochs: 300,
            demos: 200,
            proprio: &[keys::JOINT_POS],
        },
        other => {
            return Err(PolicyError::Config(format!(
                "unknown task {other:?} (expected coin, nut or peg)"
            )))
        }
    };
    Ok(s)
}

/// Camera names of the spec with one of `roles`, in the spec's order.
fn cameras(spec: &DatasetSpec, roles: &[CameraRole]) -> Vec<String> {
    spec.cameras
        .iter()
        .filter(|c| roles.contains(&c.role))
        .map(|c| c.name.clone())
        .collect()
}

/// Modules `m` of the spec for which every key `keys_of(m)` is recorded, in the spec's array order.
fn modules_with(spec: &DatasetSpec, keys_of: &dyn Fn(&str) -> Vec<String>) -> Vec<String> {
    let recorded: Vec<&str> = spec.arrays.iter().map(|a| a.key.as_str()).collect();
    let mut out: Vec<String> = Vec::new();
    for a in &spec.arrays {
        let Some(m) = keys::Key::parse(&a.key).and_then(|k| k.module().map(str::to_string)) else {
            continue;
        };
        if !out.contains(&m) && keys_of(&m).iter().all(|k| recorded.contains(&k.as_str())) {
            out.push(m);
        }
    }
    out
}

/// The observation groups of `modality` over `spec` with the proprioception keys `proprio`: `fe` (or
/// `tactile`), `wrist`, `proprio`, then `plate` for W+FE+P. An error names what the dataset lacks (and
/// how to record it).
pub fn modality_groups(
    modality: Modality,
    spec: &DatasetSpec,
    proprio: &[&str],
) -> Result<Vec<GroupConfig>> {
    let missing = |what: &str, hint: &str| {
        PolicyError::Input(format!(
            "modality {modality}: the dataset has no {what}{hint}"
        ))
    };
    let camera_group = |name: &str, members: Vec<String>| GroupConfig {
        name: name.into(),
        kind: GroupKind::Camera,
        members,
        dims: vec![],
        per_member: false,
    };
    let mut groups = Vec::new();
    match modality {
        Modality::W => {}
        Modality::WM | Modality::WFE | Modality::WFEP => {
            let roles: &[CameraRole] = if modality == Modality::WM {
                &[CameraRole::FingertipTip]
            } else {
                &[CameraRole::FingertipTip, CameraRole::FingertipRoot]
            };
            let fe = cameras(spec, roles);
            if fe.is_empty() {
                return Err(missing("FingerEye cameras", ""));
            }
            groups.push(camera_group("fe", fe));
        }
        Modality::WT => {
            let modules = modules_with(spec, &|m| vec![keys::tactile(m)]);
            if modules.is_empty() {
                return Err(missing(
                    "tactile maps (obs/<module>/tactile)",
                    "; collect with `sim collect --tactile`",
                ));
            }
            groups.push(GroupConfig {
                name: "tactile".into(),
                kind: GroupKind::Tactile,
                members: modules,
                dims: vec![],
                per_member: false,
            });
        }
    }
    let wrist = cameras(spec, &[CameraRole::Wrist]);
    if wrist.is_empty() {
        return Err(missing("wrist camera", ""));
    }
    groups.push(camera_group("wrist", wrist));
    let mut members = Vec::new();
    let mut dims = Vec::new();
    for key in proprio {
        let a = spec
            .arrays
            .iter()
            .find(|a| a.key == *key)
            .ok_or_else(|| missing(&format!("proprioception array {key:?}"), ""))?;
        members.push((*key).to_string());
        dims.push(a.frame_len() as usize);
    }
    if members.is_empty() {
        return Err(PolicyError::Config(
            "no proprioception keys: the policy always reads proprioception".into(),
        ));
    }
    groups.push(GroupConfig {
        name: "proprio".into(),
        kind: GroupKind::Vector,
        members,
        dims,
        per_member: false,
    });
    if modality == Modality::WFEP {
        let modules = modules_with(spec, &|m| vec![keys::delta_l(m), keys::delta_l_valid(m)]);
        if modules.is_empty() {
            return Err(missing(
                "sensed plate poses (obs/<module>/delta_l with delta_l_valid)",
                "; collect with `sim collect --sensing`",
            ));
        }
        groups.push(GroupConfig {
            name: "plate".into(),
            kind: GroupKind::Plate,
            members: modules,
            dims: vec![],
            per_member: false,
        });
    }
    Ok(groups)
}

/// A preset (`paper` or `quick`) set up for `task` with `modality` over `spec`: the task's T_p/T_a,
/// proprioception and (for `paper`) epochs, the modality's groups, the action width from the spec, and
/// every demonstration in training (no validation split). The summary width stays the preset's until
/// the caller reads it from the cache.
pub fn task_preset(
    preset: &str,
    task: &str,
    modality: Modality,
    spec: &DatasetSpec,
) -> Result<PolicyConfig> {
    let settings = task_settings(task)?;
    let mut c = PolicyConfig::preset(preset)?;
    c.groups = modality_groups(modality, spec, settings.proprio)?;
    c.modality = Some(modality);
    c.model.horizon = settings.horizon;
    c.model.n_action_steps = settings.n_action_steps;
    let action = spec
        .arrays
        .iter()
        .find(|a| a.key == c.action_key)
        .ok_or_else(|| {
            PolicyError::Input(format!(
                "the dataset has no action array {:?}",
                c.action_key
            ))
        })?;
    c.model.action_dim = action.frame_len() as usize;
    // The paper's protocol: every demonstration trains; the twin's rollouts are the measure.
    c.train.val_fraction = 0.0;
    if preset == "paper" {
        c.train.epochs = Some(settings.epochs);
    }
    c.validate()?;
    Ok(c)
}

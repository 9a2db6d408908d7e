//! Contact onset on the press-depth signal (press depth = −δz, metres, positive when pressed).
//!
//! A contact starts when the press depth exceeds a per-object threshold on `debounce_frames`
//! consecutive valid frames, and ends when it falls below `threshold − hysteresis` on as many
//! consecutive valid frames. The reported onset is the *first* frame of the debounced run, so debounce
//! delays the detection but not the onset time. Invalid frames (no depth, or a non-finite one) neither
//! count toward a run nor break it: contact tends to occlude tags exactly at onset, and a dropout
//! there should not restart the evidence; the caller sees dropouts through its own frame timeout.
//!
//! [`OnsetPresets`] holds per-object thresholds: the paper's nine delicate-grasping objects are built in
//! (`presets/delicate_objects.toml`), and a user file can replace or add objects by name.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// The built-in preset file: the paper's Table "Hyperparameters for delicate grasping".
pub const BUILTIN_PRESETS_TOML: &str = include_str!("../presets/delicate_objects.toml");

/// What can go wrong configuring onset detection or loading presets.
#[derive(Debug, thiserror::Error)]
pub enum OnsetError {
    /// A detector setting is out of range.
    #[error("invalid onset configuration: `{field}` = {value}: {rule}")]
    Config {
        /// The offending field.
        field: &'static str,
        /// The value as given.
        value: String,
        /// What the value must satisfy.
        rule: &'static str,
    },
    /// An object preset is out of range.
    #[error("object preset `{name}`: `{field}` = {value}: {rule}")]
    Preset {
        /// The object's name.
        name: String,
        /// The offending field.
        field: &'static str,
        /// The value as given.
        value: String,
        /// What the value must satisfy.
        rule: &'static str,
    },
    /// The same object name appears twice in one file.
    #[error("object `{name}` appears more than once in {origin}")]
    Duplicate {
        /// The repeated name.
        name: String,
        /// Which file.
        origin: String,
    },
    /// The preset text is not valid TOML or has unknown or missing fields.
    #[error("parsing object presets from {origin}: {source}")]
    Parse {
        /// Which file.
        origin: String,
        /// The parser's error.
        #[source]
        source: Box<toml::de::Error>,
    },
    /// No preset has the requested name.
    #[error("unknown object `{name}`; known objects: {known}")]
    UnknownObject {
        /// The name asked for.
        name: String,
        /// The known names, comma-separated.
        known: String,
    },
    /// A preset file could not be read.
    #[error("reading object presets {path:?}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
}

fn one() -> u32 {
    1
}

/// Contact-onset detector settings. SI units.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OnsetConfig {
    /// Press depth above which the plate counts as pressed, metres (> 0).
    pub threshold_m: f64,
    /// Consecutive valid frames above the threshold needed to declare contact, and below the release
    /// level to declare release (≥ 1; 1 = no debounce).
    #[serde(default = "one")]
    pub debounce_frames: u32,
    /// Release level below the threshold, metres (0 ≤ hysteresis < threshold): contact ends when the
    /// press depth drops below `threshold_m − hysteresis_m`.
    #[serde(default)]
    pub hysteresis_m: f64,
}

impl OnsetConfig {
    /// A configuration with `threshold_m`, no debounce and no hysteresis.
    pub fn new(threshold_m: f64) -> Self {
        Self {
            threshold_m,
            debounce_frames: 1,
            hysteresis_m: 0.0,
        }
    }

    /// Checks the ranges documented on the fields.
    pub fn validate(&self) -> Result<(), OnsetError> {
        let bad = |field, value: String, rule| Err(OnsetError::Config { field, value, rule });
        if !(self.threshold_m > 0.0 && self.threshold_m.is_finite()) {
            return bad(
                "threshold_m",
                self.threshold_m.to_string(),
                "must be finite and > 0",
            );
        }
        if self.debounce_frames == 0 {
            return bad("debounce_frames", "0".into(), "must be ≥ 1");
        }
        if !(self.hysteresis_m >= 0.0 && self.hysteresis_m < self.threshold_m) {
            return bad(
                "hysteresis_m",
                self.hysteresis_m.to_string(),
                "must be ≥ 0 and < threshold_m",
            );
        }
        Ok(())
    }

    /// The press depth below which a contact is released, metres.
    pub fn release_m(&self) -> f64 {
        self.threshold_m - self.hysteresis_m
    }
}

/// A detected contact onset.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Onset {
    /// Timestamp of the first frame of the debounced run above the threshold, ns.
    pub timestamp_ns: u64,
    /// Index of that frame (counting every `update` since creation or reset, valid or not).
    pub frame: u64,
    /// Press depth of that frame, metres.
    pub press_depth_m: f64,
    /// Timestamp of the frame that completed the debounce run, ns.
    pub detected_timestamp_ns: u64,
    /// Index of the frame that completed the debounce run.
    pub detected_frame: u64,
}

/// A change of contact state reported by [`OnsetDetector::update`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub enum OnsetEvent {
    /// Contact began.
    Contact(Onset),
    /// Contact ended; timestamp and index of the first frame of the debounced run below release.
    Release {
        /// Timestamp of the first frame below the release level, ns.
        timestamp_ns: u64,
        /// Index of that frame.
        frame: u64,
    },
}

/// Debounced, hysteretic threshold detector on press depth. Allocation-free.
#[derive(Clone, Debug)]
pub struct OnsetDetector {
    cfg: OnsetConfig,
    frame: u64,
    in_contact: bool,
    run_len: u32,
    run_start: (u64, u64, f64),
    onset: Option<Onset>,
}

impl OnsetDetector {
    /// A detector in the no-contact state; `cfg` is validated.
    pub fn new(cfg: OnsetConfig) -> Result<Self, OnsetError> {
        cfg.validate()?;
        Ok(Self {
            cfg,
            frame: 0,
            in_contact: false,
            run_len: 0,
            run_start: (0, 0, 0.0),
            onset: None,
        })
    }

    /// The settings.
    pub fn config(&self) -> &OnsetConfig {
        &self.cfg
    }

    /// Feeds one frame. `press_depth_m` is `None` (or non-finite) for an invalid frame, which advances
    /// the frame index but neither counts toward nor breaks a debounce run. Returns the state change
    /// this frame completed, if any.
    pub fn update(&mut self, timestamp_ns: u64, press_depth_m: Option<f64>) -> Option<OnsetEvent> {
        let frame = self.frame;
        self.frame += 1;
        let depth = press_depth_m.filter(|d| d.is_finite())?;
        // Toward the other state: above the threshold while free, below release while in contact.
        let toward = if self.in_contact {
            depth < self.cfg.release_m()
        } else {
            depth > self.cfg.threshold_m
        };
        if !toward {
            self.run_len = 0;
            return None;
        }
        if self.run_len == 0 {
            self.run_start = (timestamp_ns, frame, depth);
        }
        self.run_len += 1;
        if self.run_len < self.cfg.debounce_frames {
            return None;
        }
        self.run_len = 0;
        self.in_contact = !self.in_contact;
        let (start_ns, start_frame, start_depth) = self.run_start;
        if self.in_contact {
            let onset = Onset {
                timestamp_ns: start_ns,
                frame: start_frame,
                press_depth_m: start_depth,
                detected_timestamp_ns: timestamp_ns,
                detected_frame: frame,
            };
            self.onset = Some(onset);
            Some(OnsetEvent::Contact(onset))
        } else {
            Some(OnsetEvent::Release {
                timestamp_ns: start_ns,
                frame: start_frame,
            })
        }
    }

    /// Whether the plate is currently in (debounced) contact.
    pub fn in_contact(&self) -> bool {
        self.in_contact
    }

    /// The most recent onset since creation or [`reset`](Self::reset) (kept after a release).
    pub fn onset(&self) -> Option<Onset> {
        self.onset
    }

    /// Frames fed since creation or reset.
    pub fn frames(&self) -> u64 {
        self.frame
    }

    /// Back to the no-contact state with frame index 0.
    pub fn reset(&mut self) {
        *self = Self {
            cfg: self.cfg,
            frame: 0,
            in_contact: false,
            run_len: 0,
            run_start: (0, 0, 0.0),
            onset: None,
        };
    }
}

fn default_dt() -> f64 {
    0.02
}

/// One object's delicate-grasp parameters (file units: mm, s).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObjectPreset {
    /// Key used to select the object, e.g. `grape`.
    pub name: String,
    /// Human-readable name, e.g. `0.7 mm pencil lead`.
    pub label: String,
    /// Contact threshold on press depth, mm.
    pub threshold_mm: f64,
    /// Frames of the initial → target interpolation.
    pub total_frames: u32,
    /// Control period, s.
    #[serde(default = "default_dt")]
    pub control_dt_s: f64,
    /// Debounce frames (default 1).
    #[serde(default = "one")]
    pub debounce_frames: u32,
    /// Hysteresis, mm (default 0).
    #[serde(default)]
    pub hysteresis_mm: f64,
}

impl ObjectPreset {
    /// The detector settings in SI units.
    pub fn onset_config(&self) -> OnsetConfig {
        OnsetConfig {
            threshold_m: self.threshold_mm * 1e-3,
            debounce_frames: self.debounce_frames,
            hysteresis_m: self.hysteresis_mm * 1e-3,
        }
    }

    /// Checks every field; errors name the object.
    pub fn validate(&self) -> Result<(), OnsetError> {
        let bad = |field, value: String, rule| {
            Err(OnsetError::Preset {
                name: self.name.clone(),
                field,
                value,
                rule,
            })
        };
        if self.name.trim().is_empty() || self.name.chars().any(char::is_whitespace) {
            return bad(
                "name",
                format!("{:?}", self.name),
                "must be non-empty without spaces",
            );
        }
        if !(self.threshold_mm > 0.0 && self.threshold_mm.is_finite()) {
            return bad(
                "threshold_mm",
                self.threshold_mm.to_string(),
                "must be finite and > 0",
            );
        }
        if self.total_frames == 0 {
            return bad("total_frames", "0".into(), "must be ≥ 1");
        }
        if !(self.control_dt_s > 0.0 && self.control_dt_s.is_finite()) {
            return bad(
                "control_dt_s",
                self.control_dt_s.to_string(),
                "must be finite and > 0",
            );
        }
        self.onset_config().validate().map_err(|e| match e {
            OnsetError::Config { field, value, rule } => OnsetError::Preset {
                name: self.name.clone(),
                field: match field {
                    "hysteresis_m" => "hysteresis_mm",
                    other => other,
                },
                value,
                rule,
            },
            other => other,
        })
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct PresetDoc {
    object: Vec<ObjectPreset>,
}

/// A set of object presets, in file order.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct OnsetPresets {
    /// The objects.
    pub objects: Vec<ObjectPreset>,
}

impl OnsetPresets {
    /// The paper's nine objects (`presets/delicate_objects.toml`).
    pub fn builtin() -> Self {
        #[allow(clippy::expect_used)] // a compile-time constant, checked by a unit test
        Self::from_toml_str(BUILTIN_PRESETS_TOML, "the built-in presets")
            .expect("the built-in presets are valid")
    }

    /// Parses and validates `[[object]]` tables; `origin` names the source in errors.
    pub fn from_toml_str(s: &str, origin: &str) -> Result<Self, OnsetError> {
        let doc: PresetDoc = toml::from_str(s).map_err(|e| OnsetError::Parse {
            origin: origin.to_string(),
            source: Box::new(e),
        })?;
        for (i, o) in doc.object.iter().enumerate() {
            o.validate()?;
            if doc.object[..i].iter().any(|p| p.name == o.name) {
                return Err(OnsetError::Duplicate {
                    name: o.name.clone(),
                    origin: origin.to_string(),
                });
            }
        }
        Ok(Self {
            objects: doc.object,
        })
    }

    /// Reads and validates a preset file.
    pub fn load(path: &Path) -> Result<Self, OnsetError> {
        let s = std::fs::read_to_string(path).map_err(|source| OnsetError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_toml_str(&s, &format!("{path:?}"))
    }

    /// Merges `overrides` into `self`: an object with a known name replaces that entry as a whole
    /// (fields it leaves out take their defaults, not the old values) and keeps its position; new
    /// names are appended in the override file's order.
    pub fn merge(&mut self, overrides: OnsetPresets) {
        for o in overrides.objects {
            match self.objects.iter_mut().find(|p| p.name == o.name) {
                Some(slot) => *slot = o,
                None => self.objects.push(o),
            }
        }
    }

    /// The built-in presets with a user file merged over them (see [`merge`](Self::merge)).
    pub fn builtin_with_overrides(path: Option<&Path>) -> Result<Self, OnsetError> {
        let mut presets = Self::builtin();
        if let Some(p) = path {
            presets.merge(Self::load(p)?);
        }
        Ok(presets)
    }

    /// The preset called `name`.
    pub fn get(&self, name: &str) -> Result<&ObjectPreset, OnsetError> {
        self.objects
            .iter()
            .find(|p| p.name == name)
            .ok_or_else(|| OnsetError::UnknownObject {
                name: name.to_string(),
                known: self
                    .objects
                    .iter()
                    .map(|p| p.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", "),
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn feed(det: &mut OnsetDetector, depths: &[Option<f64>]) -> Vec<(usize, OnsetEvent)> {
        depths
            .iter()
            .enumerate()
            .filter_map(|(i, d)| det.update(1000 * i as u64, *d).map(|e| (i, e)))
            .collect()
    }

    #[test]
    fn debounce_reports_the_first_frame_of_the_run() {
        let mut det = OnsetDetector::new(OnsetConfig {
            threshold_m: 1.0,
            debounce_frames: 3,
            hysteresis_m: 0.0,
        })
        .unwrap();
        // Frame 2 is a lone spike, frames 4.. are a real press, frame 6 is invalid (skipped).
        let d = [0.0, 0.5, 2.0, 0.5, 1.5, 1.6, f64::NAN, 1.7, 1.8];
        let ev = feed(&mut det, &d.map(Some));
        assert_eq!(ev.len(), 1, "{ev:?}");
        let (at, OnsetEvent::Contact(o)) = ev[0] else {
            panic!("{ev:?}")
        };
        assert_eq!((at, o.frame, o.timestamp_ns), (7, 4, 4000));
        assert_eq!((o.detected_frame, o.detected_timestamp_ns), (7, 7000));
        assert_eq!(o.press_depth_m, 1.5);
        assert!(det.in_contact());
        assert_eq!(det.onset(), Some(o));
    }

    #[test]
    fn hysteresis_holds_contact_until_below_release() {
        let cfg = OnsetConfig {
            threshold_m: 1.0,
            debounce_frames: 2,
            hysteresis_m: 0.4,
        };
        let mut det = OnsetDetector::new(cfg).unwrap();
        let d = [1.1, 1.2, 0.9, 0.7, 0.5, 0.7, 0.5, 0.55, 1.2];
        let ev = feed(&mut det, &d.map(Some));
        assert!(matches!(ev[0], (1, OnsetEvent::Contact(o)) if o.frame == 0));
        // 0.9 and 0.7 are above release (0.6); 0.5 at 4 is broken by 0.7; 0.5, 0.55 release from 6.
        assert_eq!(
            ev[1],
            (
                7,
                OnsetEvent::Release {
                    timestamp_ns: 6000,
                    frame: 6
                }
            )
        );
        assert_eq!(ev.len(), 2);
        assert!(!det.in_contact());
        assert_eq!(det.onset().map(|o| o.frame), Some(0), "kept after release");
        det.reset();
        assert_eq!(
            (det.onset(), det.frames(), det.in_contact()),
            (None, 0, false)
        );
    }

    #[test]
    fn invalid_frames_never_count_as_contact() {
        let mut det = OnsetDetector::new(OnsetConfig::new(1e-5)).unwrap();
        for (i, d) in [
            None,
            Some(f64::NAN),
            Some(f64::INFINITY),
            Some(f64::NEG_INFINITY),
        ]
        .into_iter()
        .cycle()
        .take(100)
        .enumerate()
        {
            assert_eq!(det.update(i as u64, d), None);
        }
        assert!(!det.in_contact());
        assert_eq!(det.frames(), 100);
    }

    #[test]
    fn config_validation_names_the_field() {
        let cases = [
            (OnsetConfig::new(0.0), "threshold_m"),
            (OnsetConfig::new(f64::NAN), "threshold_m"),
            (
                OnsetConfig {
                    debounce_frames: 0,
                    ..OnsetConfig::new(1e-5)
                },
                "debounce_frames",
            ),
            (
                OnsetConfig {
                    hysteresis_m: 1e-5,
                    ..OnsetConfig::new(1e-5)
                },
                "hysteresis_m",
            ),
            (
                OnsetConfig {
                    hysteresis_m: -1e-6,
                    ..OnsetConfig::new(1e-5)
                },
                "hysteresis_m",
            ),
        ];
        for (cfg, field) in cases {
            let e = OnsetDetector::new(cfg).unwrap_err();
            assert!(e.to_string().contains(field), "{e}");
        }
    }

    #[test]
    fn builtin_presets_match_the_paper_table() {
        let p = OnsetPresets::builtin();
        let table = [
            ("pencil-lead", 0.02, 15),
            ("chip", 0.10, 30),
            ("dessert-cup", 0.05, 10),
            ("seaweed", 0.01, 150),
            ("grape", 0.06, 10),
            ("cone", 0.10, 20),
            ("eggshell", 0.05, 20),
            ("wafer", 0.05, 5),
            ("balloon", 0.05, 3),
        ];
        assert_eq!(p.objects.len(), table.len());
        for (name, thr, frames) in table {
            let o = p.get(name).unwrap();
            assert_eq!((o.threshold_mm, o.total_frames), (thr, frames), "{name}");
            assert_eq!(o.control_dt_s, 0.02, "{name}");
            assert!((o.onset_config().threshold_m - thr * 1e-3).abs() < 1e-15);
        }
        let e = p.get("egg").unwrap_err().to_string();
        assert!(
            e.contains("unknown object `egg`") && e.contains("eggshell, wafer"),
            "{e}"
        );
    }

    #[test]
    fn preset_files_are_validated_and_merged_by_name() {
        let obj = |name: &str, thr: &str, frames: &str| {
            format!("[[object]]\nname = \"{name}\"\nlabel = \"x\"\nthreshold_mm = {thr}\ntotal_frames = {frames}\n")
        };
        let err = |s: &str| {
            OnsetPresets::from_toml_str(s, "t.toml")
                .unwrap_err()
                .to_string()
        };
        assert!(err(&obj("plum", "0.0", "10")).contains("`plum`: `threshold_mm`"));
        assert!(err(&obj("plum", "-1", "10")).contains("`plum`: `threshold_mm`"));
        assert!(err(&obj("plum", "0.1", "0")).contains("`plum`: `total_frames`"));
        let e = err(&(obj("plum", "0.1", "5") + "hysteresis_mm = 0.2\n"));
        assert!(e.contains("`plum`: `hysteresis_mm`"), "{e}");
        let e = err(&(obj("plum", "0.1", "5") + "colour = \"red\"\n"));
        assert!(e.contains("unknown field `colour`"), "{e}");
        let e = err(&(obj("plum", "0.1", "5") + &obj("plum", "0.2", "5")));
        assert!(e.contains("`plum` appears more than once in t.toml"), "{e}");

        let mut p = OnsetPresets::builtin();
        let over = obj("grape", "0.08", "12") + "debounce_frames = 2\n" + &obj("plum", "0.03", "8");
        p.merge(OnsetPresets::from_toml_str(&over, "t.toml").unwrap());
        assert_eq!(p.objects.len(), 10);
        let g = p.get("grape").unwrap();
        assert_eq!(
            (g.threshold_mm, g.total_frames, g.debounce_frames),
            (0.08, 12, 2)
        );
        assert_eq!(p.objects[4].name, "grape", "replaced in place");
        assert_eq!(p.objects[9].name, "plum", "new names appended");
    }
}

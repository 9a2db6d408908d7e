//! Our MJCF model of the right LEAP Hand on a position-controlled wrist, with FingerEye modules on
//! the index and thumb tips (optionally the middle), each plate a separate body on six virtual joints.
//!
//! Kinematics and link geometry are the numbers of `research/leap-hand-facts.md` (joint origins,
//! axes, ranges; collision boxes; holder and plate extents), written here as our own MJCF. Frames:
//! the palm frame has +x toward the fingertips and −z on the pad side, so the wrist body's identity
//! orientation holds the pads facing down (−z world).
//!
//! Plate joints, in chain order inside the plate body: slide x, y, z then hinge x, y, z about the
//! plate link frame, whose local −x is the outward normal. Our plate frame (`design.md`: z out of the
//! fingertip, away from the camera) is x = local z, y = local y, z = −local x, so pressing (local +x)
//! is δz < 0 and press depth = −δz, as everywhere else.

use std::fmt::Write as _;

use fingereye_sense::wrench::WrenchModel;
use nalgebra::Matrix6;

use crate::SimError;

/// A collision box: half sizes and centre in its link frame.
type BoxGeom = ([f64; 3], [f64; 3]);

/// A palm collision box: full size, centre, optional Euler angles (rad).
type PalmBox = ([f64; 3], [f64; 3], Option<[f64; 3]>);

/// One link: name, parent-frame offset (pos, quat w x y z), its joint (name, range; local axis
/// −z as every LEAP joint) if any, collision boxes and inertial (mass, diagonal inertia).
struct Link {
    name: String,
    pos: [f64; 3],
    quat: [f64; 4],
    joint: Option<(String, [f64; 2])>,
    boxes: Vec<BoxGeom>,
    mass: f64,
    inertia: [f64; 3],
}

/// The plate springs of one module, in our plate frame.
#[derive(Clone, Debug, PartialEq)]
pub struct PlateSpring {
    /// Stiffness K: rows fx … τz, columns δx … δθz (N/m, N/rad, N·m/m, N·m/rad), our plate axes,
    /// symmetric (an elastic structure's stiffness is, by Maxwell–Betti reciprocity).
    pub k: Matrix6<f64>,
    /// Apply the whole of K (true, the default) or only its diagonal (each axis an independent
    /// spring, as the twin did before K's coupled terms were applied).
    pub coupled: bool,
    /// Damping as a fraction of critical (1: critical) at the plate's effective mass/inertia.
    pub damping_ratio: f64,
    /// Plate mass (ring + acrylic), kg.
    pub mass_kg: f64,
    /// Largest ω·dt allowed for the plate's stiffest mode (ω bounded by the largest row sum of
    /// |M^-½·K·M^-½|, M the joints' mass and armature): MuJoCo integrates springs explicitly, so a
    /// stiff spring on a 4 g plate needs armature to stay stable; each joint gets just the armature
    /// that brings its row to this bound (default 1.0, half the undamped stability limit of 2), so
    /// the other axes keep their true inertia and fast response.
    pub max_omega_dt: f64,
}

/// A plate's springs in MuJoCo's joint coordinates (slide x, y, z, hinge x, y, z of the plate
/// link frame) at one time step: what the MJCF joints and the coupling force are built from.
#[derive(Clone, Debug, PartialEq)]
pub struct JointSprings {
    /// Stiffness, joint coordinates (the diagonal goes to the MJCF joints, the rest is applied as a
    /// generalised force every step).
    pub k: Matrix6<f64>,
    /// Damping, likewise split.
    pub c: Matrix6<f64>,
    /// Armature per joint, kg or kg·m².
    pub armature: [f64; 6],
}

/// Suffixes of a plate's six joint names (`<module>_plate_<suffix>`), in chain order.
pub const PLATE_JOINTS: [&str; 6] = ["sx", "sy", "sz", "hx", "hy", "hz"];

/// The plate's principal inertia about its frame axes (local x thickness 11 mm, y 41.69 mm, z 30 mm).
fn plate_inertia(mass: f64) -> [f64; 3] {
    let (a, b, c) = (0.011f64, 0.04169f64, 0.030f64);
    [
        mass * (b * b + c * c) / 12.0,
        mass * (a * a + c * c) / 12.0,
        mass * (a * a + b * b) / 12.0,
    ]
}

/// The joints' masses (kg, kg·m²) raised just enough that every mode of `k` has ω² ≤ `omega2_max`.
///
/// The modes' ω² are the eigenvalues of M^-½·K·M^-½, and each is at most the largest row sum of its
/// magnitudes (Gershgorin), so that bound is pushed under `omega2_max` row by row: a joint whose row
/// exceeds it gets mass. Raising m_i by f divides its diagonal term by f and its coupling terms by √f,
/// so a few passes with f = row / bound settle where no row exceeds it, and a last pass with f² (which
/// brings any row under the bound at once and only lowers the others) makes sure. Bounding each row
/// of the mass-normalised matrix, not K's row against one joint's mass, matters: a tilt hinge of the
/// 4 g plate (0.3 to 0.9 g·cm²) couples to a slide through terms like 1 N/rad, which against the
/// hinge's inertia alone looks like a 1000 rad/s mode that does not exist, and the armature that bought
/// it off made the tilts 6–8 times too heavy (their inertial deflection under the finger's
/// acceleration likewise).
fn stable_masses(k: &Matrix6<f64>, mass: [f64; 6], omega2_max: f64) -> [f64; 6] {
    let row = |m: &[f64; 6], i: usize| -> f64 {
        (0..6).map(|j| k[(i, j)].abs() / (m[i] * m[j]).sqrt()).sum()
    };
    let mut m = mass;
    for pass in 0..=8 {
        let last = pass == 8;
        for i in 0..6 {
            let r = row(&m, i);
            if r > omega2_max {
                let f = r / omega2_max;
                m[i] *= if last { f * f } else { f };
            }
        }
    }
    m
}

/// Our plate-frame ΔL from the plate joints' coordinates: δ_ours = T·q (local slide x is our −z,
/// y is y, z is x; the hinges likewise). A generalised force is Tᵀ·W, a stiffness TᵀKT.
fn ours_from_joints() -> Matrix6<f64> {
    let mut t = Matrix6::zeros();
    for (row, col, sign) in [
        (0, 2, 1.0),
        (1, 1, 1.0),
        (2, 0, -1.0),
        (3, 5, 1.0),
        (4, 4, 1.0),
        (5, 3, -1.0),
    ] {
        t[(row, col)] = sign;
    }
    t
}

impl PlateSpring {
    /// The stiffness of a wrench model (its symmetric part: the antisymmetric rest of a fitted K
    /// is fit error, and a non-conservative spring could feed energy into the plate), with critical
    /// damping and the default plate mass and armature. Fails unless K is positive definite.
    pub fn from_model(model: &WrenchModel) -> Result<Self, SimError> {
        let k = (model.k + model.k.transpose()) * 0.5;
        if let Some(i) = (0..6).find(|&i| !(k[(i, i)] > 0.0 && k[(i, i)].is_finite())) {
            return Err(SimError::Config {
                field: "plate stiffness",
                message: format!(
                    "the wrench model's K[{i}][{i}] = {} is not a positive stiffness",
                    k[(i, i)]
                ),
            });
        }
        if k.iter().any(|v| !v.is_finite()) || k.cholesky().is_none() {
            return Err(SimError::Config {
                field: "plate stiffness",
                message: "the wrench model's K is not positive definite: some deformation would \
                          store no energy, and the plate would drift along it"
                    .to_owned(),
            });
        }
        Ok(Self {
            k,
            coupled: true,
            damping_ratio: 1.0,
            mass_kg: 0.004,
            max_omega_dt: 1.0,
        })
    }

    /// The stiffness of each axis alone, K's diagonal (N/m, then N·m/rad).
    pub fn diagonal(&self) -> [f64; 6] {
        std::array::from_fn(|i| self.k[(i, i)])
    }

    /// The stiffness actually applied: K, or its diagonal when not coupled.
    pub fn applied_stiffness(&self) -> Matrix6<f64> {
        if self.coupled {
            self.k
        } else {
            Matrix6::from_diagonal(&self.k.diagonal())
        }
    }

    /// What each plate joint moves: the plate's mass on the slides, its principal inertia (local x,
    /// y, z) on the hinges; armature comes on top.
    fn joint_masses(&self) -> [f64; 6] {
        let inertia = plate_inertia(self.mass_kg);
        std::array::from_fn(|j| if j < 3 { self.mass_kg } else { inertia[j - 3] })
    }

    /// The springs in joint coordinates at time step `dt`: K, armature from the bound on ω·dt,
    /// and the damping matrix that makes every mode `damping_ratio` of critical,
    /// C = 2ζ·M½·√(M^-½·K·M^-½)·M½ with M the joints' mass and armature (for a diagonal K this is
    /// 2ζ√(k·m) per joint).
    pub fn joint_springs(&self, dt: f64) -> JointSprings {
        let t = ours_from_joints();
        let k = t.transpose() * self.applied_stiffness() * t;
        let mass = self.joint_masses();
        let with_armature = stable_masses(&k, mass, (self.max_omega_dt / dt).powi(2));
        let armature: [f64; 6] = std::array::from_fn(|j| with_armature[j] - mass[j]);
        let m_half: [f64; 6] = std::array::from_fn(|j| with_armature[j].sqrt());
        let a = Matrix6::from_fn(|i, j| k[(i, j)] / (m_half[i] * m_half[j]));
        let eig = a.symmetric_eigen();
        let root = eig.eigenvectors
            * Matrix6::from_diagonal(&eig.eigenvalues.map(|l| l.max(0.0).sqrt()))
            * eig.eigenvectors.transpose();
        let c = Matrix6::from_fn(|i, j| {
            2.0 * self.damping_ratio * m_half[i] * root[(i, j)] * m_half[j]
        });
        JointSprings { k, c, armature }
    }
}

/// How the hand is built.
#[derive(Clone, Debug, PartialEq)]
pub struct HandConfig {
    /// Plate springs (all modules alike).
    pub plate: PlateSpring,
    /// Also put a module on the middle finger.
    pub middle_module: bool,
    /// Position gain of the finger servos, N·m/rad (Dynamixel XC330-class: about 3).
    pub finger_kp: f64,
    /// Velocity gain of the finger servos, N·m·s/rad.
    pub finger_kv: f64,
    /// Torque limit of the finger servos, N·m (the LEAP's effort limit 0.95).
    pub finger_torque_limit: f64,
    /// Reflected rotor inertia of each finger servo, kg·m² (armature; default 0.001).
    pub finger_armature: f64,
    /// Position gain of the wrist (the xArm's Cartesian position control), N/m.
    pub wrist_kp: f64,
    /// Force limit of the wrist, N.
    pub wrist_force_limit: f64,
}

impl HandConfig {
    /// Defaults with the plate springs of `model`.
    pub fn new(plate: PlateSpring) -> Self {
        Self {
            plate,
            middle_module: false,
            finger_kp: 3.0,
            finger_kv: 0.08,
            finger_torque_limit: 0.95,
            finger_armature: 0.001,
            wrist_kp: 3000.0,
            wrist_force_limit: 60.0,
        }
    }
}

/// The LEAP joints in the order every joint vector of the twin uses (actuators, poses, actions,
/// datasets): the LEAP motor ids, `leap_0` … `leap_15`, as on the rig, so a twin dataset and a rig
/// dataset name a joint alike. Index 0–3, middle 4–7, ring 8–11, thumb 12–15; within each long
/// finger MCP side (`leap_0`), MCP flexion, PIP, DIP, although the kinematic chain has the flexion
/// first.
pub const HAND_JOINTS: [&str; 16] = [
    "leap_0", "leap_1", "leap_2", "leap_3", "leap_4", "leap_5", "leap_6", "leap_7", "leap_8",
    "leap_9", "leap_10", "leap_11", "leap_12", "leap_13", "leap_14", "leap_15",
];

/// Modules by name: the plate body names are `<module>_plate`, the holder `<module>_holder`.
pub const MODULES: [&str; 3] = ["index", "thumb", "middle"];

const Q_MCP: [f64; 4] = [0.500003, 0.5, 0.5, -0.499997];
const Q_SIDE: [f64; 4] = [0.500003, -0.5, -0.499997, 0.5];
const Q_PIP: [f64; 4] = [0.500003, 0.5, -0.5, 0.499997];
const ID: [f64; 4] = [1.0, 0.0, 0.0, 0.0];

/// Half-size and centre of a box given by full size and centre.
fn bx(size: [f64; 3], centre: [f64; 3]) -> BoxGeom {
    ([size[0] / 2.0, size[1] / 2.0, size[2] / 2.0], centre)
}

/// The chain of one long finger (index/middle/ring) up to its holder.
fn long_finger(prefix: &str, mcp_pos: [f64; 3], dip_y: f64, joints: [&str; 4]) -> Vec<Link> {
    let mcp_boxes = vec![
        bx([0.02, 0.006, 0.034], [0.0, 0.018, 0.0147]),
        bx([0.028, 0.04, 0.02], [-0.027, 0.042, 0.015]),
        bx([0.034, 0.006, 0.02], [-0.0262, 0.02, 0.0146]),
        bx([0.02, 0.024, 0.008], [-0.0295, 0.035, 0.029]),
    ];
    let dip_boxes = vec![
        bx([0.016, 0.006, 0.026], [0.0, -0.02, 0.015]),
        bx([0.02, 0.004, 0.034], [0.0, -0.016, 0.015]),
        bx([0.034, 0.022, 0.026], [0.0075, -0.035, 0.015]),
    ];
    vec![
        Link {
            name: format!("{prefix}_mcp"),
            pos: mcp_pos,
            quat: Q_MCP,
            joint: Some((joints[0].into(), [-0.314, 2.23])),
            boxes: mcp_boxes,
            mass: 0.044,
            inertia: [1.15e-5, 7.8e-6, 1.48e-5],
        },
        Link {
            name: format!("{prefix}_pip"),
            pos: [-0.0122, 0.0381, 0.0145],
            quat: Q_SIDE,
            joint: Some((joints[1].into(), [-1.047, 1.047])),
            boxes: vec![bx([0.034, 0.026, 0.022], [0.0075, -0.0002, -0.011])],
            mass: 0.032,
            inertia: [4.8e-6, 2.9e-6, 4.2e-6],
        },
        Link {
            name: format!("{prefix}_dip"),
            pos: [0.015, 0.0143, -0.013],
            quat: Q_PIP,
            joint: Some((joints[2].into(), [-0.506, 1.885])),
            boxes: dip_boxes,
            mass: 0.037,
            inertia: [5.5e-6, 5.7e-6, 6.7e-6],
        },
        Link {
            name: format!("{prefix}_holder"),
            pos: [0.0, dip_y, 0.0002],
            quat: ID,
            joint: Some((joints[3].into(), [-0.366, 2.042])),
            // The holder body (holder-frame x −0.0037 → 0.0112, y −0.0539 → −0.0170, z −0.0005 → 0.0295).
            boxes: vec![bx([0.01497, 0.03688, 0.030], [0.003745, -0.03542, 0.0145])],
            mass: 0.016,
            inertia: [3.4e-6, 1.6e-6, 2.9e-6],
        },
    ]
}

/// The thumb chain up to its fingertip (which carries the thumb module's holder).
fn thumb() -> Vec<Link> {
    vec![
        Link {
            name: "thumb_base".into(),
            pos: [-0.0693, -0.0012, -0.0216],
            quat: [0.707109, 0.0, 0.707105, 0.0],
            joint: Some(("leap_12".into(), [-0.349, 2.094])),
            boxes: vec![bx([0.034, 0.026, 0.022], [0.0075, -0.0002, -0.011])],
            mass: 0.032,
            inertia: [4.8e-6, 2.9e-6, 4.2e-6],
        },
        Link {
            name: "thumb_pip".into(),
            pos: [0.0, 0.0143, -0.013],
            quat: Q_PIP,
            joint: Some(("leap_13".into(), [-0.47, 2.443])),
            boxes: vec![bx([0.018, 0.033, 0.004], [0.0, 0.0, -0.0015])],
            mass: 0.003,
            inertia: [6e-7, 5.5e-7, 2.2e-7],
        },
        Link {
            name: "thumb_dip".into(),
            pos: [0.0, 0.0145, -0.017],
            quat: [0.707109, -0.707105, 0.0, 0.0],
            joint: Some(("leap_14".into(), [-1.2, 1.9])),
            boxes: vec![
                bx([0.02, 0.04, 0.024], [0.0, 0.0105, -0.014]),
                bx([0.02, 0.004, 0.032], [0.0, 0.031, -0.015]),
            ],
            mass: 0.038,
            inertia: [8.5e-6, 3.8e-6, 7.7e-6],
        },
        Link {
            name: "thumb_holder".into(),
            pos: [0.0, 0.0466, 0.0002],
            quat: [0.000001, 0.0, 0.0, 1.0],
            joint: Some(("leap_15".into(), [-1.34, 1.88])),
            // Stock fingertip box and the holder body (x −0.0067 → 0.0082, y −0.0644 → −0.0275,
            // z −0.0295 → 0.0005).
            boxes: vec![
                bx([0.02, 0.036, 0.024], [0.0, -0.0085, -0.015]),
                bx([0.01497, 0.03686, 0.030], [0.000755, -0.04593, -0.0145]),
            ],
            mass: 0.049,
            inertia: [2.0e-5, 4.3e-6, 1.98e-5],
        },
    ]
}

fn v3(v: [f64; 3]) -> String {
    format!("{} {} {}", v[0], v[1], v[2])
}

fn v4(v: [f64; 4]) -> String {
    format!("{} {} {} {}", v[0], v[1], v[2], v[3])
}

/// Emits the plate body of `module` at `offset` in its holder frame.
fn plate_body(
    out: &mut String,
    module: &str,
    offset: [f64; 3],
    plate: &PlateSpring,
    normal_range: [f64; 2],
    dt: f64,
) {
    let springs = plate.joint_springs(dt);
    let inertia = plate_inertia(plate.mass_kg);
    let _ = writeln!(
        out,
        r#"<body name="{module}_plate" pos="{}" gravcomp="1">
<inertial pos="0 0 0" mass="{}" diaginertia="{}"/>"#,
        v3(offset),
        plate.mass_kg,
        v3(inertia)
    );
    let axes = ["1 0 0", "0 1 0", "0 0 1", "1 0 0", "0 1 0", "0 0 1"];
    for j in 0..6 {
        let (k, c, arm) = (springs.k[(j, j)], springs.c[(j, j)], springs.armature[j]);
        let (kind, range) = if j < 3 {
            (
                "slide",
                if j == 0 {
                    normal_range
                } else {
                    [-0.001, 0.001]
                },
            )
        } else {
            ("hinge", [-0.1, 0.1])
        };
        let _ = writeln!(
            out,
            r#"<joint name="{module}_plate_{}" type="{kind}" axis="{}" stiffness="{k}" damping="{c}" armature="{arm}" range="{} {}" limited="true"/>"#,
            PLATE_JOINTS[j], axes[j], range[0], range[1]
        );
    }
    // Ring + acrylic: local x −0.011 → 0 (outer face at −0.011), y −0.02326 → 0.01843, z ±0.015.
    let _ = writeln!(
        out,
        r#"<geom name="{module}_plate_geom" type="box" size="0.0055 0.020845 0.015" pos="-0.0055 -0.002415 0" rgba="0.7 0.85 1 0.5" contype="2" conaffinity="1" friction="1 0.02 0.0001"/>
<site name="{module}_plate_face" pos="-0.011 -0.002415 0" size="0.001"/>
</body>"#
    );
}

/// Emits a chain of links, nesting each in the previous; `tip` is called inside the last link.
fn chain(out: &mut String, links: &[Link], armature: f64, tip: &dyn Fn(&mut String)) {
    for l in links {
        let _ = writeln!(
            out,
            r#"<body name="{}" pos="{}" quat="{}" gravcomp="1">
<inertial pos="0 0 0" mass="{}" diaginertia="{}"/>"#,
            l.name,
            v3(l.pos),
            v4(l.quat),
            l.mass,
            v3(l.inertia)
        );
        if let Some((j, r)) = &l.joint {
            let _ = writeln!(
                out,
                r#"<joint name="{j}" type="hinge" axis="0 0 -1" range="{} {}" limited="true" damping="0.01" armature="{armature}"/>"#,
                r[0], r[1]
            );
        }
        for (half, centre) in &l.boxes {
            let _ = writeln!(
                out,
                r#"<geom type="box" size="{}" pos="{}" rgba="0.2 0.2 0.22 1" contype="2" conaffinity="1"/>"#,
                v3(*half),
                v3(*centre)
            );
        }
    }
    tip(out);
    for _ in links {
        out.push_str("</body>\n");
    }
}

/// The hand as MJCF pieces to splice into a scene: the wrist body (for `<worldbody>`), the
/// actuators (for `<actuator>`) and the contact exclusions (for `<contact>`).
pub struct HandMjcf {
    /// `<body name="wrist">…</body>` with three slide joints and the palm.
    pub body: String,
    /// Position actuators: `wrist_x/y/z` then the 16 LEAP joints in [`HAND_JOINTS`] order.
    pub actuators: String,
    /// `<exclude>` pairs between plates and their holders.
    pub contact: String,
}

/// Builds the hand with the wrist (palm origin) at `wrist_pos` in the world, for time step `dt`.
pub fn hand_mjcf(cfg: &HandConfig, wrist_pos: [f64; 3], dt: f64) -> HandMjcf {
    let mut b = String::new();
    let _ = writeln!(
        b,
        r#"<body name="wrist" pos="{}" gravcomp="1">
<inertial pos="0 0 0" mass="0.5" diaginertia="0.001 0.001 0.001"/>
<joint name="wrist_x" type="slide" axis="1 0 0" damping="60" range="-0.3 0.3" limited="true"/>
<joint name="wrist_y" type="slide" axis="0 1 0" damping="60" range="-0.3 0.3" limited="true"/>
<joint name="wrist_z" type="slide" axis="0 0 1" damping="60" range="-0.3 0.3" limited="true"/>
<body name="palm" gravcomp="1">
<inertial pos="-0.048 -0.036 -0.012" mass="0.237" diaginertia="0.000354 0.000261 0.000529"/>"#,
        v3(wrist_pos)
    );
    let palm_boxes: [PalmBox; 8] = [
        ([0.022, 0.026, 0.034], [-0.009, 0.008, -0.011], None),
        ([0.022, 0.026, 0.034], [-0.009, -0.037, -0.011], None),
        ([0.022, 0.026, 0.034], [-0.009, -0.082, -0.011], None),
        (
            [0.058, 0.02, 0.046],
            [-0.066, -0.078, -0.0115],
            Some([0.0, 0.0, -0.2967]),
        ),
        ([0.02, 0.12, 0.03], [-0.03, -0.035, -0.003], None),
        ([0.024, 0.116, 0.046], [-0.048, -0.033, -0.0115], None),
        ([0.044, 0.052, 0.046], [-0.078, -0.053, -0.0115], None),
        ([0.044, 0.056, 0.004], [-0.078, -0.003, 0.01], None),
    ];
    for (size, centre, euler) in palm_boxes {
        let e = euler.map_or(String::new(), |e| format!(r#" euler="{}""#, v3(e)));
        let _ = writeln!(
            b,
            r#"<geom type="box" size="{}" pos="{}"{e} rgba="0.2 0.2 0.22 1" contype="2" conaffinity="1"/>"#,
            v3([size[0] / 2.0, size[1] / 2.0, size[2] / 2.0]),
            v3(centre)
        );
    }
    let plate = cfg.plate.clone();
    let plate2 = cfg.plate.clone();
    let plate3 = cfg.plate.clone();
    let index = long_finger(
        "index",
        [-0.007, 0.023, -0.0187],
        -0.0361,
        ["leap_1", "leap_0", "leap_2", "leap_3"],
    );
    chain(
        &mut b,
        &index,
        cfg.finger_armature,
        &move |o: &mut String| {
            plate_body(
                o,
                "index",
                [-0.0037, -0.03543, 0.0145],
                &plate,
                [-0.001, 0.001],
                dt,
            )
        },
    );
    let middle = long_finger(
        "middle",
        [-0.0071, -0.0224, -0.0187],
        -0.0361,
        ["leap_5", "leap_4", "leap_6", "leap_7"],
    );
    let with_middle = cfg.middle_module;
    chain(
        &mut b,
        &middle,
        cfg.finger_armature,
        &move |o: &mut String| {
            if with_middle {
                plate_body(
                    o,
                    "middle",
                    [-0.0037, -0.03543, 0.0145],
                    &plate2,
                    [-0.001, 0.001],
                    dt,
                )
            }
        },
    );
    let ring = long_finger(
        "ring",
        [-0.00709, -0.0678, -0.0187],
        -0.03609,
        ["leap_9", "leap_8", "leap_10", "leap_11"],
    );
    chain(&mut b, &ring, cfg.finger_armature, &|_o: &mut String| {});
    chain(
        &mut b,
        &thumb(),
        cfg.finger_armature,
        &move |o: &mut String| {
            plate_body(
                o,
                "thumb",
                [-0.0067, -0.04593, -0.0145],
                &plate3,
                [-0.001, 0.002],
                dt,
            )
        },
    );
    b.push_str("</body>\n</body>\n");

    let mut a = String::new();
    for axis in ["x", "y", "z"] {
        let _ = writeln!(
            a,
            r#"<position name="wrist_{axis}" joint="wrist_{axis}" kp="{}" forcerange="-{f} {f}" forcelimited="true" ctrlrange="-0.3 0.3" ctrllimited="true"/>"#,
            cfg.wrist_kp,
            f = cfg.wrist_force_limit
        );
    }
    for j in HAND_JOINTS {
        let _ = writeln!(
            a,
            r#"<position name="{j}" joint="{j}" kp="{}" kv="{}" forcerange="-{t} {t}" forcelimited="true"/>"#,
            cfg.finger_kp,
            cfg.finger_kv,
            t = cfg.finger_torque_limit
        );
    }
    let mut c = String::new();
    for (m, holder) in [
        ("index", "index_holder"),
        ("thumb", "thumb_holder"),
        ("middle", "middle_holder"),
    ] {
        if m != "middle" || cfg.middle_module {
            let _ = writeln!(c, r#"<exclude body1="{m}_plate" body2="{holder}"/>"#);
        }
    }
    HandMjcf {
        body: b,
        actuators: a,
        contact: c,
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)] // test set-up: a failure is a failed test

    use super::*;

    /// M^-½·X·M^-½ for the joints' mass-plus-armature M.
    fn mass_normalised(
        spring: &PlateSpring,
        joints: &JointSprings,
        x: &Matrix6<f64>,
    ) -> Matrix6<f64> {
        let mass = spring.joint_masses();
        let m: [f64; 6] = std::array::from_fn(|j| mass[j] + joints.armature[j]);
        Matrix6::from_fn(|i, j| x[(i, j)] / (m[i] * m[j]).sqrt())
    }

    #[test]
    fn joint_stiffness_is_k_seen_through_the_joint_axes() {
        let spring = PlateSpring::from_model(&WrenchModel::reference()).unwrap();
        let joints = spring.joint_springs(0.002);
        // Local slide x is our −z, slide z our x; hinge x our −θz: K[z][θz] keeps its sign (two
        // flips), K[x][θy] (slide z, hinge y) too, K[y][θx] (slide y, hinge z) too.
        assert_eq!(joints.k[(0, 0)], spring.k[(2, 2)]);
        assert_eq!(joints.k[(2, 2)], spring.k[(0, 0)]);
        assert_eq!(joints.k[(0, 3)], spring.k[(2, 5)]);
        assert_eq!(joints.k[(2, 4)], spring.k[(0, 4)]);
        assert_eq!(joints.k[(1, 5)], spring.k[(1, 3)]);
        assert_eq!(joints.k[(2, 1)], spring.k[(0, 1)]);
        // A sign that flips: our δz against our δθx → local −slide x against hinge z.
        let mut k = spring.k;
        k[(2, 3)] = 1.0;
        k[(3, 2)] = 1.0;
        let flipped = PlateSpring {
            k,
            ..spring.clone()
        }
        .joint_springs(0.002);
        assert_eq!(flipped.k[(0, 5)], -1.0);
    }

    #[test]
    fn every_mode_is_stable_and_critically_damped() {
        let spring = PlateSpring::from_model(&WrenchModel::reference()).unwrap();
        let dt = 0.002;
        let joints = spring.joint_springs(dt);
        let a = mass_normalised(&spring, &joints, &joints.k);
        let omega_max = a.symmetric_eigenvalues().max().sqrt();
        assert!(
            omega_max * dt <= spring.max_omega_dt + 1e-12,
            "ω·dt {}",
            omega_max * dt
        );
        // No more armature than the bound needs: only the twist (hinge x, 0.6 N·m/rad on 0.9 g·cm²,
        // an 826 rad/s mode) is too stiff for 2 ms; the slides and the tilts keep their true inertia.
        assert!(
            omega_max * dt > 0.9 * spring.max_omega_dt,
            "ω·dt {}",
            omega_max * dt
        );
        assert!(joints.armature[3] > 0.0);
        for j in [0, 1, 2, 4, 5] {
            assert_eq!(joints.armature[j], 0.0, "joint {j}");
        }
        // At 1 ms every mode is below the bound as it is: no armature at all.
        assert_eq!(spring.joint_springs(0.001).armature, [0.0; 6]);
        // Critical damping of every mode: (M^-½ C M^-½)² = 4ζ²·M^-½ K M^-½.
        let d = mass_normalised(&spring, &joints, &joints.c);
        let residual = (d * d - a * 4.0).norm() / a.norm();
        assert!(residual < 1e-9, "{residual}");
        // A diagonal K keeps the per-joint formula 2ζ√(k·m).
        let diagonal = PlateSpring {
            coupled: false,
            ..spring.clone()
        };
        let joints = diagonal.joint_springs(dt);
        let mass = spring.joint_masses();
        for j in 0..6 {
            let m = mass[j] + joints.armature[j];
            let expected = 2.0 * (joints.k[(j, j)] * m).sqrt();
            assert!((joints.c[(j, j)] / expected - 1.0).abs() < 1e-12);
            assert!(joints
                .k
                .row(j)
                .iter()
                .enumerate()
                .all(|(i, v)| i == j || *v == 0.0));
        }
    }

    #[test]
    fn a_stiffness_that_is_not_positive_definite_is_refused() {
        let mut model = WrenchModel::reference();
        // A correlation above 1 between δx and δθy: positive diagonal, an indefinite K.
        let c = 1.2 * (model.k[(0, 0)] * model.k[(4, 4)]).sqrt();
        model.k[(0, 4)] = c;
        model.k[(4, 0)] = c;
        let err = PlateSpring::from_model(&model).unwrap_err();
        assert!(err.to_string().contains("positive definite"), "{err}");
        model.k[(3, 3)] = -1.0;
        assert!(PlateSpring::from_model(&model).is_err());
    }
}

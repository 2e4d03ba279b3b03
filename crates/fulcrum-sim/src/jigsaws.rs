//! Recorded surgeon motion in the kinematics format of JIGSAWS (Gao et al., "JHU-ISI Gesture and
//! Skill Assessment Working Set", MICCAI M2CAI workshop 2014): one sample per line at 30 Hz, 76
//! whitespace-separated numbers: four blocks of 19 (master left, master right, instrument left,
//! instrument right), each position (3, m), rotation matrix (9, row-major), linear velocity (3,
//! m/s), angular velocity (3, rad/s) and gripper angle (1, rad).
//!
//! A malformed file is refused with the line and column of the first bad field.

use nalgebra::{Matrix3, Vector3};

/// Samples per second of the recordings.
pub const RATE_HZ: f64 = 30.0;
/// Numbers per line.
pub const FIELDS: usize = 76;

/// One arm's sample.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ArmSample {
    /// Position (m).
    pub p: Vector3<f64>,
    /// Rotation, as recorded (row-major in the file); not exactly orthonormal after rounding.
    pub r: Matrix3<f64>,
    /// Linear velocity (m/s).
    pub v: Vector3<f64>,
    /// Angular velocity (rad/s).
    pub w: Vector3<f64>,
    /// Gripper angle (rad).
    pub gripper: f64,
}

/// One line of a recording.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Frame {
    /// Master tool manipulators: left, right.
    pub master: [ArmSample; 2],
    /// Patient-side instruments: left, right.
    pub instrument: [ArmSample; 2],
}

/// Which hand.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Hand {
    /// The left master.
    Left,
    /// The right master.
    Right,
}

/// Why a recording was refused.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum JigsawsError {
    /// A field is not a finite number.
    #[error("{origin}:{line}:{column}: field {field} `{text}` is not a finite number")]
    BadNumber {
        /// File name.
        origin: String,
        /// Line (1-based).
        line: usize,
        /// Column of the field's first character (1-based).
        column: usize,
        /// Field index (1-based).
        field: usize,
        /// The text.
        text: String,
    },
    /// A line has the wrong number of fields.
    #[error("{origin}:{line}:{column}: {found} fields, expected {FIELDS}")]
    FieldCount {
        /// File name.
        origin: String,
        /// Line (1-based).
        line: usize,
        /// Column just after the last field, or of the first extra field (1-based).
        column: usize,
        /// Fields found.
        found: usize,
    },
    /// No samples at all.
    #[error("{origin}: no samples")]
    Empty {
        /// File name.
        origin: String,
    },
}

/// Parses a recording; `origin` names it in errors. Blank lines are skipped.
pub fn parse(text: &str, origin: &str) -> Result<Vec<Frame>, JigsawsError> {
    let mut frames = Vec::new();
    for (ln, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let mut values = [0.0; FIELDS];
        let mut count = 0;
        let mut pos = 0;
        for tok in line.split_whitespace() {
            let column = line[pos..].find(tok).map_or(pos, |i| pos + i) + 1;
            pos = column - 1 + tok.len();
            if count == FIELDS {
                return Err(JigsawsError::FieldCount {
                    origin: origin.into(),
                    line: ln + 1,
                    column,
                    found: line.split_whitespace().count(),
                });
            }
            match tok.parse::<f64>() {
                Ok(v) if v.is_finite() => values[count] = v,
                _ => {
                    return Err(JigsawsError::BadNumber {
                        origin: origin.into(),
                        line: ln + 1,
                        column,
                        field: count + 1,
                        text: tok.into(),
                    });
                }
            }
            count += 1;
        }
        if count != FIELDS {
            return Err(JigsawsError::FieldCount {
                origin: origin.into(),
                line: ln + 1,
                column: pos + 1,
                found: count,
            });
        }
        let arm = |b: usize| {
            let f = &values[19 * b..19 * (b + 1)];
            ArmSample {
                p: Vector3::new(f[0], f[1], f[2]),
                r: Matrix3::new(f[3], f[4], f[5], f[6], f[7], f[8], f[9], f[10], f[11]),
                v: Vector3::new(f[12], f[13], f[14]),
                w: Vector3::new(f[15], f[16], f[17]),
                gripper: f[18],
            }
        };
        frames.push(Frame { master: [arm(0), arm(1)], instrument: [arm(2), arm(3)] });
    }
    if frames.is_empty() {
        return Err(JigsawsError::Empty { origin: origin.into() });
    }
    Ok(frames)
}

/// The nearest rotation to a recorded matrix (polar decomposition by SVD).
pub fn orthonormalize(r: &Matrix3<f64>) -> Matrix3<f64> {
    let svd = r.svd(true, true);
    let (u, vt) = (svd.u.expect("requested"), svd.v_t.expect("requested"));
    let mut q = u * vt;
    if q.determinant() < 0.0 {
        let mut u2 = u;
        u2.column_mut(2).neg_mut();
        q = u2 * vt;
    }
    q
}

/// Writes frames in the same format (for generated test data and round trips).
pub fn format(frames: &[Frame]) -> String {
    let mut out = String::new();
    for f in frames {
        let mut fields = Vec::with_capacity(FIELDS);
        for a in f.master.iter().chain(f.instrument.iter()) {
            fields.extend(a.p.iter());
            for i in 0..3 {
                for j in 0..3 {
                    fields.push(a.r[(i, j)]);
                }
            }
            fields.extend(a.v.iter());
            fields.extend(a.w.iter());
            fields.push(a.gripper);
        }
        let line: Vec<String> = fields.iter().map(|v| format!("{v:15.8}")).collect();
        out.push_str(&line.join(" "));
        out.push('\n');
    }
    out
}

/// How one hand of a recording is mapped onto this project's master: the recorded handle
/// position `p` becomes `offset + scale r_align (p - centre)` in the master's base frame, and its
/// orientation `R` becomes `r_align R r_tool`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReplayMapping {
    /// Which master of the recording.
    pub hand: Hand,
    /// The recorded point mapped to `offset` (m, recording frame).
    pub centre: Vector3<f64>,
    /// Where it lands (m, master base frame).
    pub offset: Vector3<f64>,
    /// Scale from recorded to master motion.
    pub scale: f64,
    /// Rotation from recording to master-base directions.
    pub r_align: Matrix3<f64>,
    /// Orientation offset on the handle side.
    pub r_tool: Matrix3<f64>,
}

impl ReplayMapping {
    /// Fits a mapping to the workspace of a master: the recording's mean position goes to the
    /// handle's home position, the recording's largest excursion from it is scaled to `reach` (m),
    /// directions are kept (`r_align = I`) and the first frame's orientation goes to the home
    /// orientation.
    pub fn fit(frames: &[Frame], hand: Hand, master: &fulcrum_kinematics::MasterModel, reach: f64) -> Self {
        let arm = |f: &Frame| f.master[hand as usize];
        let n = frames.len().max(1) as f64;
        let centre = frames.iter().map(|f| arm(f).p).sum::<Vector3<f64>>() / n;
        let extent = frames.iter().map(|f| (arm(f).p - centre).norm()).fold(0.0, f64::max);
        let home = master.fk(&[0.0; 6]);
        let r_align = Matrix3::identity();
        let r0 = frames.first().map_or(Matrix3::identity(), |f| orthonormalize(&arm(f).r));
        Self {
            hand,
            centre,
            offset: home.p,
            scale: if extent > 0.0 { reach / extent } else { 1.0 },
            r_align,
            r_tool: (r_align * r0).transpose() * home.r,
        }
    }

    /// Fits one mapping to both hands of a recording, `[left, right]`: one scale (the larger
    /// hand's largest excursion from its mean to `reach`) and one rotation (the recording's
    /// directions kept in the console frame, turned into each master's base by `bases`, the
    /// masters' base orientations in the console), so that the two hands move relative to each
    /// other as recorded; each hand's mean lands at its master's home (the clutch anchors the
    /// slave's motion at engagement, so where each hand sits shifts neither instrument).
    pub fn fit_hands(
        frames: &[Frame],
        master: &fulcrum_kinematics::MasterModel,
        reach: f64,
        bases: [Matrix3<f64>; 2],
    ) -> [Self; 2] {
        let [l, r] = [Hand::Left, Hand::Right].map(|h| Self::fit(frames, h, master, reach));
        let scale = l.scale.min(r.scale);
        let home = master.fk(&[0.0; 6]);
        [(l, bases[0]), (r, bases[1])].map(|(m, base)| {
            let r_align = base.transpose();
            let r0 = frames.first().map_or(Matrix3::identity(), |f| orthonormalize(&f.master[m.hand as usize].r));
            Self { scale, r_align, r_tool: (r_align * r0).transpose() * home.r, ..m }
        })
    }

    /// The master handle pose asked for by one frame.
    pub fn handle_pose(&self, f: &Frame) -> fulcrum_kinematics::Se3 {
        let a = f.master[self.hand as usize];
        fulcrum_kinematics::Se3::new(
            self.r_align * orthonormalize(&a.r) * self.r_tool,
            self.offset + self.r_align * (a.p - self.centre) * self.scale,
        )
    }
}

/// The master joints that follow a recording, frame by frame through the master's damped
/// least-squares IK seeded with the previous frame, and each frame's residual (weighted twist
/// error; near zero where the pose is inside the master's reach).
pub fn replay(
    frames: &[Frame],
    mapping: &ReplayMapping,
    master: &fulcrum_kinematics::MasterModel,
) -> Vec<([f64; 6], f64)> {
    let opts = fulcrum_kinematics::master::DlsOptions::default();
    let mut q = [0.0; 6];
    frames
        .iter()
        .map(|f| {
            let (sol, err) = master.ik_dls_nearest(&mapping.handle_pose(f), &q, &opts);
            q = sol;
            (sol, err)
        })
        .collect()
}

//! The settings of a camera-pose certification: `PoseOptions` (stopping rules, budgets, the cube grid) and
//! `BoundOrder` (which relaxation the cube test uses, docs/method.md §9.2).

/// The relaxation of the cube test (docs/method.md §9.2).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BoundOrder {
    /// Cones widened by √3σ (the paper's zeroth-order bound).
    Zeroth,
    /// First-order rotation model (paper §5) where r_D ≤ 1.2, the point-dependent zeroth-order bound above.
    First,
}

impl BoundOrder {
    /// The name the Python API uses: `"first"` or `"zeroth"`.
    pub fn name(self) -> &'static str {
        match self {
            BoundOrder::First => "first",
            BoundOrder::Zeroth => "zeroth",
        }
    }

    /// The relaxation of a name (`"first"`, `"zeroth"`).
    pub fn from_name(name: &str) -> Result<BoundOrder, crate::bnb::SettingsError> {
        match name {
            "first" => Ok(BoundOrder::First),
            "zeroth" => Ok(BoundOrder::Zeroth),
            other => Err(crate::bnb::SettingsError(format!(
                "bound must be 'first' or 'zeroth', got '{other}'"
            ))),
        }
    }
}

/// Settings of [`certify_pose`](crate::abspose::search::certify_pose). Angles are radians; cubes live in
/// angle-axis space (the rotation vector of the cam_from_world rotation R).
#[derive(Clone, Debug)]
pub struct PoseOptions {
    /// Relative gap: stop when UB − LB ≤ max(gap_abs, gap_rel·UB) (dimensionless).
    pub gap_rel: f64,
    /// Absolute gap, radians (see `gap_rel`).
    pub gap_abs: f64,
    /// Wall-clock limit of the search, seconds, from the start of the initial estimate; the bounding pass gets
    /// max(0.1·time_limit_s, 0.5) seconds. On expiry the bounds are still valid.
    pub time_limit_s: f64,
    /// Budget of cube tests (`crate::bnb::UNLIMITED`: none).
    pub max_cubes: u64,
    /// Above this many live cubes the search goes deepest-first (bounded memory).
    pub max_alive: usize,
    /// Cubes tested in parallel per batch; the upper bound only changes between batches.
    pub batch_size: usize,
    /// The cube test's relaxation.
    pub bound: BoundOrder,
    /// Cubes whose children would have a half-side below this (radians, angle-axis) are set aside, not split.
    pub min_half_side: f64,
    /// Number of initial cubes per axis over [−π, π]³ (angle-axis).
    pub initial_divisions: usize,
    /// Constraints in the first SOCP of a cube test; violated ones are added lazily.
    pub initial_constraints: usize,
}

/// The defaults: a 1% gap, 60 s, no cube budget, the first-order relaxation.
impl Default for PoseOptions {
    fn default() -> Self {
        PoseOptions {
            gap_rel: 0.01,
            gap_abs: 0.0,
            time_limit_s: 60.0,
            max_cubes: crate::bnb::UNLIMITED,
            max_alive: 2_000_000,
            batch_size: 4096,
            bound: BoundOrder::First,
            min_half_side: 1e-9,
            initial_divisions: 4,
            initial_constraints: 10,
        }
    }
}

/// Largest rotation radius r_D (radians) of a cube at which the first-order model is used (g(1.2) ≈ 0.80 rad < π/2,
/// docs/method.md §9.2 Lemma 11).
pub(crate) const FIRST_ORDER_MAX_RADIUS: f64 = 1.2;

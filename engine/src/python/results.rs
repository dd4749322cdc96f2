//! The certifiers' results as Python classes (typed in certinit/_core.pyi): frozen, get-only attributes, numpy
//! arrays for the pose and the per-correspondence data, a one-line `__repr__`. Python cannot construct them.
//!
//! Units and frames are the engine's: angles in radians; relative pose: `R` = cam2_from_cam1's rotation, `c` the
//! unit centre of camera 2 in the camera-1 frame; camera pose: `R` = cam_from_world's rotation, `C` the centre in
//! world coordinates.

use crate::abspose::PoseResult;
use crate::bnb::{PhaseStats, SearchSummary};
use crate::geometry::*;
use crate::relpose::coupled::CoupledCounters;
use crate::relpose::outliers::OutlierCertificate;
use crate::relpose::region::Witness as EngineWitness;
use crate::relpose::search::{RegionResult, SearchResult as RelposeResult};
use numpy::{PyArray1, PyArray2, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyTuple;

/// Counts for one subdivision depth (a "phase" of the breadth-first search).
#[pyclass(frozen, get_all, module = "certinit._core")]
pub struct Phase {
    depth: u32,
    half_side_rad: f64,
    tested: u64,
    pruned_strip: u64,
    pruned_lp: u64,
    pruned_lazy: u64,
    pruned_coupled: u64,
    survived: u64,
    seconds: f64,
    examined_pruned: u64,
    examined_feasible: u64,
    split_untested: u64,
}

#[pymethods]
impl Phase {
    fn __repr__(&self) -> String {
        format!(
            "Phase(depth={}, half_side_rad={}, tested={}, survived={}, pruned strip/lp/lazy/coupled={}/{}/{}/{}, \
             {:.3} s)",
            self.depth,
            sci(self.half_side_rad),
            self.tested,
            self.survived,
            self.pruned_strip,
            self.pruned_lp,
            self.pruned_lazy,
            self.pruned_coupled,
            self.seconds
        )
    }
}

/// The coupled first-order test's work in the cube tests of a relative-pose search, and its rare fallbacks (each
/// fallback only keeps a cube the test could not decide; none is a soundness event).
#[pyclass(frozen, get_all, module = "certinit._core")]
pub struct CoupledStats {
    tests: u64,
    pruned: u64,
    pruned_by_prefix: u64,
    shrink_tests: u64,
    shrink_pruned: u64,
    box_unproven: u64,
    box_fallbacks: u64,
    unverified_certificates: u64,
    zeroth_order_fallbacks: u64,
    /// Correspondences whose coupled rows were tried (`zeroth_order_fallbacks` of them fell back).
    correspondences: u64,
}

#[pymethods]
impl CoupledStats {
    fn __repr__(&self) -> String {
        format!(
            "CoupledStats(tests={}, pruned={}, pruned_by_prefix={}, shrink_tests={}, shrink_pruned={}, \
             box_unproven={}, box_fallbacks={}, unverified_certificates={}, zeroth_order_fallbacks={}, \
             correspondences={})",
            self.tests,
            self.pruned,
            self.pruned_by_prefix,
            self.shrink_tests,
            self.shrink_pruned,
            self.box_unproven,
            self.box_fallbacks,
            self.unverified_certificates,
            self.zeroth_order_fallbacks,
            self.correspondences
        )
    }
}

/// A pose of error ≤ the region level beyond a threshold of the returned one (relative pose).
#[pyclass(frozen, get_all, module = "certinit._core")]
pub struct Witness {
    #[pyo3(name = "R")]
    r: Py<PyArray2<f64>>,
    c: Py<PyArray1<f64>>,
    cost: f64,
}

#[pymethods]
impl Witness {
    fn __repr__(&self, py: Python<'_>) -> String {
        let c = self.c.bind(py).to_vec().unwrap_or_default();
        format!("Witness(cost={} rad, c={})", sci(self.cost), fmt_vec(&c))
    }
}

/// The certified pose region of a relative-pose search (docs/method.md §8).
#[pyclass(frozen, get_all, module = "certinit._core")]
pub struct Region {
    level: f64,
    rotation_extent: f64,
    translation_extent: f64,
    pinned: bool,
    witness: Option<Py<Witness>>,
    rotation_achieved: Option<f64>,
    translation_achieved: Option<f64>,
    rotation_pose: Option<Py<Witness>>,
    translation_pose: Option<Py<Witness>>,
    rotation_capped: bool,
    translation_capped: bool,
    extents_complete: Option<bool>,
    extent_cubes: u64,
    extent_seconds: f64,
}

#[pymethods]
impl Region {
    fn __repr__(&self, py: Python<'_>) -> String {
        let w = match &self.witness {
            None => "None".to_string(),
            Some(w) => w.get().__repr__(py),
        };
        format!(
            "Region(level={} rad, rotation_extent={:.4} rad, translation_extent={:.4} rad, pinned={}, witness={w})",
            sci(self.level),
            self.rotation_extent,
            self.translation_extent,
            if self.pinned { "True" } else { "False" },
        )
    }
}

/// What both certifiers return: the shared branch-and-bound result (base of the two result classes).
#[pyclass(frozen, get_all, subclass, module = "certinit._core")]
pub struct SearchResult {
    #[pyo3(name = "R")]
    r: Py<PyArray2<f64>>,
    upper: f64,
    lower: f64,
    status: &'static str,
    errors: Py<PyArray1<f64>>,
    phases: Py<PyTuple>,
    survivors: Py<PyArray2<f64>>,
    initial_upper: f64,
    initial_seconds: f64,
    search_seconds: f64,
    cubes_tested: u64,
    upper_improvements: u32,
    lower_from_bounding_pass: bool,
}

impl SearchResult {
    /// The fields in common, for `__repr__`.
    fn summary(&self, py: Python<'_>) -> String {
        format!(
            "status='{}', upper={} rad, lower={} rad, N={}, cubes_tested={}, phases={}, survivors={}",
            self.status,
            sci(self.upper),
            sci(self.lower),
            self.errors.bind(py).len(),
            self.cubes_tested,
            self.phases.bind(py).len(),
            self.survivors.bind(py).shape()[0],
        )
    }
}

#[pymethods]
impl SearchResult {
    fn __repr__(&self, py: Python<'_>) -> String {
        format!("SearchResult({})", self.summary(py))
    }
}

/// The relative-pose result: the shared fields plus the unit centre, the 1-D solves and the region.
#[pyclass(frozen, get_all, extends = SearchResult, module = "certinit._core")]
pub struct RelativePoseResult {
    c: Py<PyArray1<f64>>,
    one_d_solves: u64,
    coupled: Py<CoupledStats>,
    /// The coupled counters per depth of the cubes tested (index = depth; `coupled` is their sum).
    coupled_by_depth: Vec<Py<CoupledStats>>,
    region: Option<Py<Region>>,
    /// UB − LB met the gap tolerance (OPTIMAL always; AMBIGUOUS unless the search stopped at its witness).
    gap_reached: bool,
}

#[pymethods]
impl RelativePoseResult {
    fn __repr__(slf: &Bound<'_, Self>) -> String {
        let py = slf.py();
        let region = match &slf.get().region {
            None => "None".to_string(),
            Some(r) => r.get().__repr__(py),
        };
        format!(
            "RelativePoseResult({}, region={region})",
            slf.as_super().get().summary(py)
        )
    }
}

/// The camera-pose result: the shared fields plus the centre (world) and the SOCP counts.
#[pyclass(frozen, get_all, extends = SearchResult, module = "certinit._core")]
pub struct CameraPoseResult {
    #[pyo3(name = "C")]
    c: Py<PyArray1<f64>>,
    undecided: u64,
    socp_constraints: u64,
}

#[pymethods]
impl CameraPoseResult {
    fn __repr__(slf: &Bound<'_, Self>) -> String {
        let py = slf.py();
        let me = slf.get();
        format!(
            "CameraPoseResult({}, undecided={}, socp_constraints={})",
            slf.as_super().get().summary(py),
            me.undecided,
            me.socp_constraints
        )
    }
}

/// The outlier search's result (docs/method.md §10): the pose that fits the kept correspondences within τ
/// (`R`: camera-2 rotation of cam2_from_cam1, `c`: unit centre of camera 2 in the camera-1 frame; the translation is
/// −R·c), the exact errors (radians) of all correspondences at it, the kept and removed indices, the proven bound on
/// any pose's count, and the normal certificate of the kept set (its correspondences in the order of `kept`).
#[pyclass(frozen, get_all, module = "certinit._core")]
pub struct OutlierResult {
    #[pyo3(name = "R")]
    r: Py<PyArray2<f64>>,
    c: Py<PyArray1<f64>>,
    errors: Py<PyArray1<f64>>,
    kept: Py<PyArray1<u64>>,
    removed: Py<PyArray1<u64>>,
    /// Proven: no pose fits more than this many correspondences within τ.
    max_count_bound: u64,
    status: &'static str,
    bound_from_bounding_pass: bool,
    cubes_tested: u64,
    initial_count: u64,
    initial_seconds: f64,
    seconds: f64,
    kept_certificate: Option<Py<RelativePoseResult>>,
}

#[pymethods]
impl OutlierResult {
    fn __repr__(&self, py: Python<'_>) -> String {
        format!(
            "OutlierResult(status='{}', kept={}, removed={}, max_count_bound={}, cubes_tested={}, seconds={:.3})",
            self.status,
            self.kept.bind(py).len(),
            self.removed.bind(py).len(),
            self.max_count_bound,
            self.cubes_tested,
            self.seconds
        )
    }
}

/// The outlier search's result object.
pub(super) fn outlier_result<'py>(py: Python<'py>, res: &OutlierCertificate) -> PyResult<Bound<'py, OutlierResult>> {
    let o = &res.outliers;
    let idx = |v: &[usize]| PyArray1::from_vec(py, v.iter().map(|&i| i as u64).collect()).unbind();
    let kept_certificate = match &res.kept_certificate {
        Some(c) => Some(relative_pose_result(py, c)?.unbind()),
        None => None,
    };
    Bound::new(
        py,
        OutlierResult {
            r: mat_to_py(py, &o.r).unbind(),
            c: vec_to_py(py, &o.t),
            errors: PyArray1::from_slice(py, &o.errors).unbind(),
            kept: idx(&o.kept),
            removed: idx(&o.removed),
            max_count_bound: o.max_count_bound as u64,
            status: o.status.name(),
            bound_from_bounding_pass: o.bound_from_bounding_pass,
            cubes_tested: o.cubes_tested,
            initial_count: o.initial_count as u64,
            initial_seconds: o.initial_seconds,
            seconds: o.seconds,
            kept_certificate,
        },
    )
}

/// `x` as Python's `f"{x:.4e}"` writes it (two-digit signed exponent).
fn sci(x: f64) -> String {
    let s = format!("{x:.4e}");
    match s.split_once('e') {
        Some((m, e)) => {
            let (sign, digits) = e.strip_prefix('-').map_or(('+', e), |d| ('-', d));
            format!("{m}e{sign}{digits:0>2}")
        }
        None => s,
    }
}

fn fmt_vec(v: &[f64]) -> String {
    let parts: Vec<String> = v.iter().map(|x| format!("{x:.4}")).collect();
    format!("[{}]", parts.join(", "))
}

fn mat_to_py<'py>(py: Python<'py>, m: &M3) -> Bound<'py, PyArray2<f64>> {
    PyArray2::from_vec2(py, &m.iter().map(|r| r.to_vec()).collect::<Vec<_>>()).expect("3x3")
}

fn vec_to_py<'py>(py: Python<'py>, v: &V3) -> Py<PyArray1<f64>> {
    PyArray1::from_slice(py, v).unbind()
}

fn phases_to_py<'py>(py: Python<'py>, phases: &[PhaseStats]) -> PyResult<Py<PyTuple>> {
    let items = phases
        .iter()
        .map(|p| {
            Py::new(
                py,
                Phase {
                    depth: p.depth,
                    half_side_rad: p.half_side,
                    tested: p.tested,
                    pruned_strip: p.pruned_strip,
                    pruned_lp: p.pruned_lp,
                    pruned_lazy: p.pruned_lazy,
                    pruned_coupled: p.pruned_coupled,
                    survived: p.survived,
                    seconds: p.seconds,
                    examined_pruned: p.examined_pruned,
                    examined_feasible: p.examined_feasible,
                    split_untested: p.split_untested,
                },
            )
        })
        .collect::<PyResult<Vec<_>>>()?;
    Ok(PyTuple::new(py, items)?.unbind())
}

/// Live cubes as rows (centre x, y, z, half-side); (0, 4) when none is left.
fn survivors_array<'py>(py: Python<'py>, survivors: &[(V3, f64)]) -> Py<PyArray2<f64>> {
    let rows: Vec<Vec<f64>> = survivors.iter().map(|(c, h)| vec![c[0], c[1], c[2], *h]).collect();
    if rows.is_empty() {
        PyArray2::zeros(py, [0, 4], false).unbind()
    } else {
        PyArray2::from_vec2(py, &rows).expect("rows of 4").unbind()
    }
}

/// The shared fields of an engine result: `relpose::search::SearchResult` and `abspose::search::PoseResult` name
/// them alike.
/// The base object both result classes extend: the pose's rotation and the search's summary.
fn shared(py: Python<'_>, r: &M3, s: &SearchSummary) -> PyResult<SearchResult> {
    Ok(SearchResult {
        r: mat_to_py(py, r).unbind(),
        upper: s.upper,
        lower: s.lower,
        status: s.status.name(),
        errors: PyArray1::from_slice(py, &s.errors).unbind(),
        phases: phases_to_py(py, &s.phases)?,
        survivors: survivors_array(py, &s.survivors),
        initial_upper: s.initial_upper,
        initial_seconds: s.initial_seconds,
        search_seconds: s.search_seconds,
        cubes_tested: s.cubes_tested,
        upper_improvements: s.upper_improvements,
        lower_from_bounding_pass: s.lower_from_bounding_pass,
    })
}

fn witness_to_py(py: Python<'_>, w: &EngineWitness) -> PyResult<Py<Witness>> {
    Py::new(
        py,
        Witness {
            r: mat_to_py(py, &w.r).unbind(),
            c: vec_to_py(py, &w.t),
            cost: w.cost,
        },
    )
}

fn region_to_py(py: Python<'_>, reg: &RegionResult) -> PyResult<Py<Region>> {
    let witness = reg.witness.as_ref().map(|w| witness_to_py(py, w)).transpose()?;
    Py::new(
        py,
        Region {
            level: reg.level,
            rotation_extent: reg.extents.rotation,
            translation_extent: reg.extents.translation,
            pinned: reg.pinned,
            witness,
            rotation_achieved: reg.extent.map(|e| e.rotation_achieved),
            translation_achieved: reg.extent.map(|e| e.translation_achieved),
            rotation_pose: reg
                .extent
                .and_then(|e| e.rotation_pose)
                .map(|w| witness_to_py(py, &w))
                .transpose()?,
            translation_pose: reg
                .extent
                .and_then(|e| e.translation_pose)
                .map(|w| witness_to_py(py, &w))
                .transpose()?,
            rotation_capped: reg.extent.is_some_and(|e| e.rotation_capped),
            translation_capped: reg.extent.is_some_and(|e| e.translation_capped),
            extents_complete: reg.extent.map(|e| e.complete),
            extent_cubes: reg.extent.map_or(0, |e| e.cubes_tested),
            extent_seconds: reg.extent.map_or(0.0, |e| e.seconds),
        },
    )
}

fn coupled_to_py(py: Python<'_>, c: &CoupledCounters) -> PyResult<Py<CoupledStats>> {
    Py::new(
        py,
        CoupledStats {
            tests: c.tests,
            pruned: c.pruned,
            pruned_by_prefix: c.pruned_by_prefix,
            shrink_tests: c.shrink_tests,
            shrink_pruned: c.shrink_pruned,
            box_unproven: c.box_unproven,
            box_fallbacks: c.box_fallbacks,
            unverified_certificates: c.unverified,
            zeroth_order_fallbacks: c.fallbacks,
            correspondences: c.correspondences,
        },
    )
}

/// The relative-pose result object of an engine search.
pub(super) fn relative_pose_result<'py>(
    py: Python<'py>,
    res: &RelposeResult,
) -> PyResult<Bound<'py, RelativePoseResult>> {
    let base = shared(py, &res.r, &res.summary)?;
    let sub = RelativePoseResult {
        c: vec_to_py(py, &res.t),
        one_d_solves: res.one_d_solves,
        coupled: coupled_to_py(py, &res.coupled)?,
        coupled_by_depth: res
            .coupled_by_depth
            .iter()
            .map(|c| coupled_to_py(py, c))
            .collect::<PyResult<_>>()?,
        region: res.region.as_ref().map(|r| region_to_py(py, r)).transpose()?,
        gap_reached: res.gap_reached,
    };
    Bound::new(py, PyClassInitializer::from(base).add_subclass(sub))
}

/// The camera-pose result object; `centre` is the camera centre already mapped back to world coordinates.
pub(super) fn camera_pose_result<'py>(
    py: Python<'py>,
    res: &PoseResult,
    centre: V3,
) -> PyResult<Bound<'py, CameraPoseResult>> {
    let base = shared(py, &res.r, &res.summary)?;
    let sub = CameraPoseResult {
        c: vec_to_py(py, &centre),
        undecided: res.undecided,
        socp_constraints: res.socp_constraints,
    };
    Bound::new(py, PyClassInitializer::from(base).add_subclass(sub))
}

/// Registers the result classes on the module (so that `isinstance` and the stubs' names work).
pub(super) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Phase>()?;
    m.add_class::<CoupledStats>()?;
    m.add_class::<Witness>()?;
    m.add_class::<Region>()?;
    m.add_class::<SearchResult>()?;
    m.add_class::<RelativePoseResult>()?;
    m.add_class::<CameraPoseResult>()?;
    m.add_class::<OutlierResult>()?;
    Ok(())
}

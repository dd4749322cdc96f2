//! The only module that knows about Python: PyO3 + rust-numpy wrappers around the engine.
//! The search runs with the GIL released (`py.detach`). The two certifiers return the frozen result classes of
//! `results` (typed in certinit/_core.pyi); the building blocks return numpy arrays, tuples and scalars.

mod results;
mod settings;

use crate::abspose::{
    self, certify_camera_pose as certify_camera_pose_with, cube_test, normalise, BoundOrder, CubeOutcome, PoseData,
};
use crate::bnb::rotation_bound::CubeRotationBound;
use crate::geometry::*;
use crate::relpose::certify::{certify as run_certify, certify_relative_pose};
use crate::relpose::coupled::Polarisation;
use crate::relpose::cube_test::{test, Data, Outcome, Scratch};
use crate::relpose::fixed_rotation::{exact_errors, fixed_rotation_optimum};
use crate::relpose::lens::{build_lens, LensResult};
use crate::relpose::lp2d::{HalfPlane, Lp2, NeverSatisfied, Step};
use crate::relpose::search::SearchOptions;
use numpy::{PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
// Bad input to an entry point (shapes, finiteness, ranges, unknown names): a ValueError the Python side catches by
// type (`certinit._core.InputError`, re-raised by the wrappers as `certinit.InputError`).
pyo3::create_exception!(
    _core,
    InputError,
    PyValueError,
    "Bad input to an engine entry point: an array's shape, a non-finite or out-of-range value, an unknown name."
);

use crate::relpose::outliers::certify_with_outliers;
use results::{
    camera_pose_result, outlier_result, relative_pose_result, CameraPoseResult, OutlierResult, RelativePoseResult,
};
use settings::{input_error, PyCameraPoseSettings, PyRelativePoseSettings};

fn rows3(a: &PyReadonlyArray2<f64>, what: &str) -> PyResult<Vec<V3>> {
    let v = a.as_array();
    if v.ncols() != 3 {
        return Err(InputError::new_err(format!(
            "{what} must have shape (N, 3), got {:?}",
            v.shape()
        )));
    }
    Ok(v.rows().into_iter().map(|r| [r[0], r[1], r[2]]).collect())
}
fn vec3(a: &PyReadonlyArray1<f64>, what: &str) -> PyResult<V3> {
    let v = a.as_array();
    if v.len() != 3 {
        return Err(InputError::new_err(format!("{what} must have shape (3,)")));
    }
    Ok([v[0], v[1], v[2]])
}
fn mat3(a: &PyReadonlyArray2<f64>, what: &str) -> PyResult<M3> {
    let v = a.as_array();
    if v.shape() != [3, 3] {
        return Err(InputError::new_err(format!("{what} must have shape (3, 3)")));
    }
    Ok([
        [v[[0, 0]], v[[0, 1]], v[[0, 2]]],
        [v[[1, 0]], v[[1, 1]], v[[1, 2]]],
        [v[[2, 0]], v[[2, 1]], v[[2, 2]]],
    ])
}
fn data_of(r1: &PyReadonlyArray2<f64>, r2: &PyReadonlyArray2<f64>) -> PyResult<Data> {
    let v = rows3(r1, "rays1")?;
    let vp = rows3(r2, "rays2")?;
    if v.len() != vp.len() {
        return Err(InputError::new_err("rays1 and rays2 must have the same number of rows"));
    }
    Ok(Data {
        v: v.into_iter().map(normalize).collect(),
        vp: vp.into_iter().map(normalize).collect(),
    })
}
fn with_threads<T: Send>(threads: Option<usize>, f: impl FnOnce() -> T + Send) -> PyResult<T> {
    match threads {
        None => Ok(f()),
        Some(n) => {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(n.max(1))
                .build()
                .map_err(|e| PyRuntimeError::new_err(format!("cannot start {n} threads: {e}")))?;
            Ok(pool.install(f))
        }
    }
}
/// Certify the relative pose under `settings` (a checked `RelativePoseSettings`) from the candidate rotations
/// `initial_rotations` (K, 3, 3); returns a `RelativePoseResult` (certinit/relative_pose.py is the typed wrapper).
/// `ablation`: the benchmark-only switches of the search's options, by name.
#[pyfunction]
#[pyo3(signature = (rays1, rays2, initial_rotations, settings, threads=None, ablation=None))]
fn certify<'py>(
    py: Python<'py>,
    rays1: PyReadonlyArray2<f64>,
    rays2: PyReadonlyArray2<f64>,
    initial_rotations: PyReadonlyArray3<f64>,
    settings: PyRef<'py, PyRelativePoseSettings>,
    threads: Option<usize>,
    ablation: Option<Bound<'py, PyDict>>,
) -> PyResult<Bound<'py, RelativePoseResult>> {
    let data = data_of(&rays1, &rays2)?;
    let init = rotations_of(&initial_rotations)?;
    let settings = settings.inner.clone();
    let res = match ablation {
        None => py
            .detach(|| with_threads(threads, || certify_relative_pose(&data, &init, &settings)))?
            .map_err(input_error)?,
        Some(ab) => {
            settings.validate().map_err(input_error)?;
            let mut opts = settings.search_options();
            apply_ablation(&mut opts, &ab)?;
            py.detach(|| with_threads(threads, || run_certify(&data, &init, &opts)))?
        }
    };
    relative_pose_result(py, &res)
}

/// The largest set of correspondences some pose fits within τ (`settings.max_error_rad`, required), among poses
/// violating at most `settings.max_outliers` (None: any number), certified (docs/method.md §10); then the normal
/// certificate of that set under `settings` (each within `settings.time_limit_s`). Returns an `OutlierResult`.
#[pyfunction]
#[pyo3(signature = (rays1, rays2, initial_rotations, settings, threads=None))]
fn certify_outliers<'py>(
    py: Python<'py>,
    rays1: PyReadonlyArray2<f64>,
    rays2: PyReadonlyArray2<f64>,
    initial_rotations: PyReadonlyArray3<f64>,
    settings: PyRef<'py, PyRelativePoseSettings>,
    threads: Option<usize>,
) -> PyResult<Bound<'py, OutlierResult>> {
    let data = data_of(&rays1, &rays2)?;
    let init = rotations_of(&initial_rotations)?;
    let settings = settings.inner.clone();
    if settings.max_error_rad.is_none() {
        return Err(InputError::new_err("certify_outliers needs max_error_rad (τ)"));
    }
    settings.validate().map_err(input_error)?;
    let (oo, opts) = (settings.outlier_options(), settings.search_options());
    let res = py.detach(|| with_threads(threads, || certify_with_outliers(&data, &init, &oo, &opts)))?;
    outlier_result(py, &res)
}

/// The (K, 3, 3) candidate rotations of an entry point.
fn rotations_of(initial_rotations: &PyReadonlyArray3<f64>) -> PyResult<Vec<M3>> {
    let ir = initial_rotations.as_array();
    if ir.ndim() != 3 || ir.shape()[1] != 3 || ir.shape()[2] != 3 {
        return Err(InputError::new_err("initial_rotations must have shape (K, 3, 3)"));
    }
    Ok((0..ir.shape()[0])
        .map(|k| {
            let mut m = [[0.0; 3]; 3];
            for i in 0..3 {
                for j in 0..3 {
                    m[i][j] = ir[[k, i, j]];
                }
            }
            m
        })
        .collect())
}

/// The benchmark-only switches of the search's options (benchmarks/ablation.py), by name: every one sound but the
/// `probe_*` ones (their results are no certificates).
fn apply_ablation(opts: &mut SearchOptions, ab: &Bound<'_, PyDict>) -> PyResult<()> {
    {
        for (k, v) in ab.iter() {
            let key: String = k.extract()?;
            match key.as_str() {
                "point_dependent" => opts.point_dependent = v.extract()?,
                "directional" => opts.directional = v.extract()?,
                "strip_test" => opts.strip_test = v.extract()?,
                "max_constraints" => opts.max_constraints = v.extract()?,
                "pivot_scan" => opts.pivot_scan = v.extract()?,
                "directional_prefix" => opts.directional_prefix = v.extract()?,
                "coupled_prefix" => opts.coupled_prefix = v.extract()?,
                "coupled_shrink" => opts.coupled_shrink = v.extract()?,
                "coupled_early" => opts.coupled_early = v.extract()?,
                "coupled_raise_min_level" => opts.coupled_raise_min_level = v.extract()?,
                "coupled_half_cap" => opts.coupled_half_cap = v.extract()?,
                "coupled_max_half" => opts.coupled_max_half = v.extract()?,
                "coupled_level_scale" => opts.coupled_level_scale = v.extract()?,
                "prefix_coupled_max_half" => opts.prefix_coupled_max_half = v.extract()?,
                "prefix_coupled_n" => opts.prefix_coupled_n = v.extract()?,
                "extent_coupled_max_half" => opts.extent_coupled_max_half = v.extract()?,
                // UNSOUND diagnostic probes (relpose/coupled/probe.rs): the result is no certificate.
                "probe_kappa_sin_theta" => opts.probe_kappa_sin_theta = v.extract()?,
                "probe_eta_zero" => opts.probe_eta_zero = v.extract()?,
                "probe_curvature_zero" => opts.probe_curvature_zero = v.extract()?,
                // Sound (docs/method.md §3.4, "The polarised curvature"): "off", "plain" or "scaled".
                "curvature_polarisation" => {
                    opts.curvature_polarisation = match v.extract::<String>()?.as_str() {
                        "off" => Polarisation::Off,
                        "plain" => Polarisation::Plain,
                        "scaled" => Polarisation::Scaled,
                        other => {
                            return Err(InputError::new_err(format!(
                                "curvature_polarisation must be \"off\", \"plain\" or \"scaled\", not {other:?}"
                            )))
                        }
                    }
                }
                _ => return Err(InputError::new_err(format!("unknown ablation switch {key:?}"))),
            }
        }
    }
    Ok(())
}

fn pose_data_of(points: &PyReadonlyArray2<f64>, rays: &PyReadonlyArray2<f64>) -> PyResult<(PoseData, V3, f64)> {
    let x = rows3(points, "points3D")?;
    let v = rows3(rays, "rays")?;
    if x.len() != v.len() {
        return Err(InputError::new_err(
            "points3D and rays must have the same number of rows",
        ));
    }
    Ok(normalise(&x, &v))
}

fn bound_of(name: &str) -> PyResult<BoundOrder> {
    BoundOrder::from_name(name).map_err(input_error)
}

/// Certify the camera pose (cam_from_world rotation R, centre C in world coordinates) under `settings` (a checked
/// `CameraPoseSettings`) from the candidates (K, 3, 3) / (K, 3); returns a `CameraPoseResult` (certinit/camera_pose.py
/// is the typed wrapper).
#[pyfunction]
#[pyo3(signature = (points3d, rays, initial_rotations, initial_centres, settings, threads=None))]
fn certify_camera_pose<'py>(
    py: Python<'py>,
    points3d: PyReadonlyArray2<f64>,
    rays: PyReadonlyArray2<f64>,
    initial_rotations: PyReadonlyArray3<f64>,
    initial_centres: PyReadonlyArray2<f64>,
    settings: PyRef<'py, PyCameraPoseSettings>,
    threads: Option<usize>,
) -> PyResult<Bound<'py, CameraPoseResult>> {
    let (data, m, s) = pose_data_of(&points3d, &rays)?;
    let ir = initial_rotations.as_array();
    let ic = rows3(&initial_centres, "initial_centres")?;
    if ir.ndim() != 3 || ir.shape()[1] != 3 || ir.shape()[2] != 3 || ir.shape()[0] != ic.len() {
        return Err(InputError::new_err(
            "initial_rotations must have shape (K, 3, 3) and initial_centres (K, 3)",
        ));
    }
    let init: Vec<(M3, V3)> = (0..ic.len())
        .map(|k| {
            let mut r = [[0.0; 3]; 3];
            for i in 0..3 {
                for j in 0..3 {
                    r[i][j] = ir[[k, i, j]];
                }
            }
            (r, scale(sub(ic[k], m), s))
        })
        .collect();
    let settings = settings.inner.clone();
    let res = py
        .detach(|| with_threads(threads, || certify_camera_pose_with(&data, &init, &settings)))?
        .map_err(input_error)?;
    camera_pose_result(py, &res, add(scale(res.c, 1.0 / s), m))
}

/// Exact per-point errors ∠(v_i, R(X_i − C)) (radians) of a camera pose.
#[pyfunction]
fn camera_pose_errors<'py>(
    py: Python<'py>,
    r: PyReadonlyArray2<f64>,
    c: PyReadonlyArray1<f64>,
    points3d: PyReadonlyArray2<f64>,
    rays: PyReadonlyArray2<f64>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let x = rows3(&points3d, "points3D")?;
    let v: Vec<V3> = rows3(&rays, "rays")?.into_iter().map(normalize).collect();
    if x.len() != v.len() {
        return Err(InputError::new_err(
            "points3D and rays must have the same number of rows",
        ));
    }
    let (r, c) = (mat3(&r, "R")?, vec3(&c, "C")?);
    Ok(PyArray1::from_vec(py, abspose::exact_errors(&PoseData { x, v }, &r, c)))
}

/// Relaxed cube test of the camera pose: "pruned" (verified: no rotation in the cube reaches eps),
/// "feasible" or "undecided".
#[pyfunction]
#[pyo3(signature = (centre, half_side, eps, points3d, rays, bound="first"))]
fn camera_cube_test(
    py: Python<'_>,
    centre: PyReadonlyArray1<f64>,
    half_side: f64,
    eps: f64,
    points3d: PyReadonlyArray2<f64>,
    rays: PyReadonlyArray2<f64>,
    bound: &str,
) -> PyResult<&'static str> {
    let (data, _, _) = pose_data_of(&points3d, &rays)?;
    let order: Vec<u32> = (0..data.x.len() as u32).collect();
    let (c, bound) = (vec3(&centre, "centre")?, bound_of(bound)?);
    // The audit calls this from worker threads: the GIL is released while the SOCP runs.
    let outcome = py.detach(|| cube_test(&data, c, half_side, eps, bound, &order, 10));
    Ok(match outcome {
        CubeOutcome::Pruned { .. } => "pruned",
        CubeOutcome::Feasible { .. } => "feasible",
        CubeOutcome::Undecided { .. } => "undecided",
    })
}

/// Best centre for a fixed rotation R (cam_from_world): (exact cost, C in world coordinates).
#[pyfunction]
fn camera_fixed_rotation_optimum<'py>(
    py: Python<'py>,
    r: PyReadonlyArray2<f64>,
    points3d: PyReadonlyArray2<f64>,
    rays: PyReadonlyArray2<f64>,
) -> PyResult<(f64, Bound<'py, PyArray1<f64>>)> {
    let (data, m, s) = pose_data_of(&points3d, &rays)?;
    let r = mat3(&r, "R")?;
    let order: Vec<u32> = (0..data.x.len() as u32).collect();
    // Start from the centre that sees the points' mean along the mean ray, at the RMS distance.
    let (e, c) = py.detach(|| abspose::fixed_rotation_optimum(&data, &r, [0.0; 3], &order, 1e-9));
    Ok((e, PyArray1::from_vec(py, add(scale(c, 1.0 / s), m).to_vec())))
}

/// Exact per-correspondence errors (radians) of the pose with camera-2 rotation R and unit centre c.
#[pyfunction]
#[pyo3(name = "exact_errors")]
fn py_exact_errors<'py>(
    py: Python<'py>,
    r: PyReadonlyArray2<f64>,
    c: PyReadonlyArray1<f64>,
    rays1: PyReadonlyArray2<f64>,
    rays2: PyReadonlyArray2<f64>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let data = data_of(&rays1, &rays2)?;
    let (r, c) = (mat3(&r, "R")?, vec3(&c, "c")?);
    let e = py.detach(|| exact_errors(&data, &r, c));
    Ok(PyArray1::from_vec(py, e))
}

/// Fixed-rotation optimum: (lo, hi, c, lo_certified).
#[pyfunction]
#[pyo3(name = "fixed_rotation_optimum", signature = (r, rays1, rays2, rel_tol=1e-9))]
fn py_fixed<'py>(
    py: Python<'py>,
    r: PyReadonlyArray2<f64>,
    rays1: PyReadonlyArray2<f64>,
    rays2: PyReadonlyArray2<f64>,
    rel_tol: f64,
) -> PyResult<(f64, f64, Bound<'py, PyArray1<f64>>, bool)> {
    let data = data_of(&rays1, &rays2)?;
    let r = mat3(&r, "R")?;
    let order: Vec<u32> = (0..data.v.len() as u32).collect();
    let opt = py.detach(|| {
        let mut s = Scratch::new();
        fixed_rotation_optimum(&data, &r, None, rel_tol, &order, &mut s)
    });
    let opt = opt.ok_or_else(|| PyRuntimeError::new_err("no optimum found (internal error)"))?;
    Ok((opt.lo, opt.hi, PyArray1::from_vec(py, opt.t.to_vec()), opt.lo_certified))
}

/// Feasibility of {p : A p + b ≥ 0} within the box [−1e6, 1e6]²: (feasible, point).
#[pyfunction]
fn lp2_feasible<'py>(
    py: Python<'py>,
    a: PyReadonlyArray2<f64>,
    b: PyReadonlyArray1<f64>,
) -> PyResult<(bool, Bound<'py, PyArray1<f64>>)> {
    let (a, b) = (a.as_array(), b.as_array());
    if a.ncols() != 2 || a.nrows() != b.len() {
        return Err(InputError::new_err("A must be (M, 2) and b (M,)"));
    }
    let mut lp = Lp2::new();
    const M: f64 = 1e6;
    lp.reset([-M, -M], [0.3, 1.0]);
    for (aa, bb) in [([1.0, 0.0], M), ([-1.0, 0.0], M), ([0.0, 1.0], M), ([0.0, -1.0], M)] {
        lp.cons.push(HalfPlane {
            a: aa,
            b: bb,
            src: u32::MAX,
        });
    }
    let mut feasible = true;
    for k in 0..a.nrows() {
        match HalfPlane::new([a[[k, 0]], a[[k, 1]]], b[k], k as u32) {
            Err(NeverSatisfied) => {
                feasible = false;
                break;
            }
            Ok(None) => {}
            Ok(Some(h)) => {
                if let Step::Infeasible(_) = lp.add(h) {
                    feasible = false;
                    break;
                }
            }
        }
    }
    Ok((feasible, PyArray1::from_vec(py, lp.p.to_vec())))
}

/// Outer cut normals of the cone hull of cap(v, a) ∪ cap(w, b); (0, 3) when there is no constraint.
#[pyfunction]
fn lens_cuts<'py>(
    py: Python<'py>,
    v: PyReadonlyArray1<f64>,
    w: PyReadonlyArray1<f64>,
    a: f64,
    b: f64,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let (v, w) = (normalize(vec3(&v, "v")?), normalize(vec3(&w, "w")?));
    match build_lens(v, w, a, b, a.sin_cos()) {
        LensResult::Free => Ok(PyArray2::zeros(py, [0, 3], false)),
        LensResult::Lens(l) => {
            Ok(PyArray2::from_vec2(py, &l.cuts().iter().map(|n| n.to_vec()).collect::<Vec<_>>()).expect("4x3"))
        }
    }
}

/// Exact membership of t in the cone hull of cap(v, a) ∪ cap(w, b) (True when there is no constraint).
#[pyfunction]
fn hull_contains(
    v: PyReadonlyArray1<f64>,
    w: PyReadonlyArray1<f64>,
    t: PyReadonlyArray1<f64>,
    a: f64,
    b: f64,
) -> PyResult<bool> {
    let (v, w, t) = (normalize(vec3(&v, "v")?), normalize(vec3(&w, "w")?), vec3(&t, "t")?);
    Ok(match build_lens(v, w, a, b, a.sin_cos()) {
        LensResult::Free => true,
        LensResult::Lens(l) => l.hull_contains(t),
    })
}

/// Bound on ∠(Rᵀp, R̄ᵀp) over the cube (centre angle-axis, half-side), per point (radians).
#[pyfunction]
#[pyo3(signature = (centre, half_side, points, point_dependent=true))]
fn rotation_radius<'py>(
    py: Python<'py>,
    centre: PyReadonlyArray1<f64>,
    half_side: f64,
    points: PyReadonlyArray2<f64>,
    point_dependent: bool,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let c = vec3(&centre, "centre")?;
    let b = CubeRotationBound::new(c, half_side, point_dependent);
    let pts = rows3(&points, "points")?;
    Ok(PyArray1::from_vec(
        py,
        pts.into_iter().map(|p| b.radius(normalize(p))).collect(),
    ))
}

/// The relaxed cube test; False = proven that no rotation in the cube reaches eps.
#[pyfunction]
#[pyo3(signature = (centre, half_side, eps, rays1, rays2, paper=false))]
fn cube_feasible(
    py: Python<'_>,
    centre: PyReadonlyArray1<f64>,
    half_side: f64,
    eps: f64,
    rays1: PyReadonlyArray2<f64>,
    rays2: PyReadonlyArray2<f64>,
    paper: bool,
) -> PyResult<bool> {
    let data = data_of(&rays1, &rays2)?;
    let c = vec3(&centre, "centre")?;
    // The audit calls this from worker threads: the GIL is released during the test.
    Ok(py.detach(|| {
        let b = CubeRotationBound::new(c, half_side, !paper);
        let cfg = crate::relpose::search::test_config(paper);
        let order: Vec<u32> = (0..data.v.len() as u32).collect();
        let mut s = Scratch::new();
        !matches!(
            test(&data, &rotation_from_rotvec(c), Some(&b), eps, &order, &cfg, &mut s),
            Outcome::Pruned { .. }
        )
    }))
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    results::register(m)?;
    settings::register(m)?;
    m.add("InputError", m.py().get_type::<InputError>())?;
    m.add_function(wrap_pyfunction!(certify, m)?)?;
    m.add_function(wrap_pyfunction!(certify_outliers, m)?)?;
    m.add_function(wrap_pyfunction!(py_exact_errors, m)?)?;
    m.add_function(wrap_pyfunction!(py_fixed, m)?)?;
    m.add_function(wrap_pyfunction!(lp2_feasible, m)?)?;
    m.add_function(wrap_pyfunction!(lens_cuts, m)?)?;
    m.add_function(wrap_pyfunction!(hull_contains, m)?)?;
    m.add_function(wrap_pyfunction!(rotation_radius, m)?)?;
    m.add_function(wrap_pyfunction!(cube_feasible, m)?)?;
    m.add_function(wrap_pyfunction!(certify_camera_pose, m)?)?;
    m.add_function(wrap_pyfunction!(camera_pose_errors, m)?)?;
    m.add_function(wrap_pyfunction!(camera_cube_test, m)?)?;
    m.add_function(wrap_pyfunction!(camera_fixed_rotation_optimum, m)?)?;
    m.add("__engine_version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}

//! Where the extent stage's cubes go, per depth (docs/benchmarks.md, "The extent stage"): one pair certified with
//! the CLI's settings and `--extents`, the stage's per-depth record printed. Not a test; a benchmark aid.
//!
//! Input file (`benchmarks/extent_stage.py --dump DIR` writes them): line 1 `focal_px`, line 2 the nine entries of
//! the start rotation (row-major) or `none`, then one correspondence a line: rays1 (3 numbers), rays2 (3 numbers).
//!
//! Usage: cargo run --release --example extent_trace -- FILE [key=value ...]
//! keys: curvature_polarisation=off|plain|scaled, coupled_max_half=F, extent_coupled_max_half=F, coupled_level_scale=F, extent_time_limit_s=F,
//! time_limit_s=F, extent_max_cubes=N, stop_if_ambiguous=true|false, threads=N.

use _core::geometry::normalize;
use _core::relpose::certify::certify;
use _core::relpose::coupled::Polarisation;
use _core::relpose::cube_test::Data;
use _core::relpose::search::SearchOptions;
use std::time::Instant;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let text = std::fs::read_to_string(&args[0]).expect("read the input file");
    let mut lines = text.lines();
    let focal: f64 = lines.next().unwrap().trim().parse().unwrap();
    let init_line = lines.next().unwrap().trim();
    let init: Vec<[[f64; 3]; 3]> = if init_line == "none" {
        vec![]
    } else {
        let x: Vec<f64> = init_line.split_whitespace().map(|w| w.parse().unwrap()).collect();
        vec![[[x[0], x[1], x[2]], [x[3], x[4], x[5]], [x[6], x[7], x[8]]]]
    };
    let (mut v, mut vp) = (vec![], vec![]);
    for l in lines.filter(|l| !l.trim().is_empty()) {
        let x: Vec<f64> = l.split_whitespace().map(|w| w.parse().unwrap()).collect();
        v.push(normalize([x[0], x[1], x[2]]));
        vp.push(normalize([x[3], x[4], x[5]]));
    }
    let data = Data { v, vp };
    // The CLI's settings (certinit.runner.pair.CertifySettings) with the extent stage on.
    let mut opts = SearchOptions {
        gap_rel: 0.01,
        gap_abs: 1e-6,
        time_limit_s: 60.0,
        consistency_level: Some((4.0 / focal).atan()),
        region_factor: 1.5,
        stop_if_ambiguous: false,
        bound_extents: true,
        extent_time_limit_s: 10.0,
        extent_max_cubes: 50_000,
        ..SearchOptions::default()
    };
    let mut threads = 1;
    for kv in &args[1..] {
        let (k, val) = kv.split_once('=').expect("key=value");
        match k {
            "curvature_polarisation" => {
                opts.curvature_polarisation = match val {
                    "off" => Polarisation::Off,
                    "plain" => Polarisation::Plain,
                    "scaled" => Polarisation::Scaled,
                    _ => panic!("off, plain or scaled"),
                }
            }
            "coupled_max_half" => opts.coupled_max_half = val.parse().unwrap(),
            "extent_coupled_max_half" => opts.extent_coupled_max_half = val.parse().unwrap(),
            "coupled_level_scale" => opts.coupled_level_scale = val.parse().unwrap(),
            "extent_time_limit_s" => opts.extent_time_limit_s = val.parse().unwrap(),
            "time_limit_s" => opts.time_limit_s = val.parse().unwrap(),
            "extent_max_cubes" => opts.extent_max_cubes = val.parse().unwrap(),
            "stop_if_ambiguous" => opts.stop_if_ambiguous = val.parse().unwrap(),
            "threads" => threads = val.parse().unwrap(),
            _ => panic!("unknown key {k}"),
        }
    }
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
    let t0 = Instant::now();
    let res = pool.install(|| certify(&data, &init, &opts));
    let secs = t0.elapsed().as_secs_f64();
    println!(
        "N {} status {:?} UB {:.4} px LB {:.4} px cubes {} total {:.2} s",
        data.v.len(),
        res.summary.status,
        res.summary.upper * focal,
        res.summary.lower * focal,
        res.summary.cubes_tested,
        secs
    );
    let Some(ext) = res.region.as_ref().and_then(|r| r.extent) else {
        println!("no extent stage");
        return;
    };
    println!(
        "extent stage: {} cubes, {:.2} s, complete {}; rotation proven/achieved {:.3}/{:.3} deg, baseline {:.3}/{:.3} deg",
        ext.cubes_tested,
        ext.seconds,
        ext.complete,
        ext.proven.rotation.to_degrees(),
        ext.rotation_achieved.to_degrees(),
        ext.proven.translation.to_degrees(),
        ext.translation_achieved.to_degrees()
    );
    println!(
        "{:>10} {:>9} {:>9} {:>9} {:>9} {:>8} {:>8} {:>8} {:>7} {:>7} {:>7} {:>7} {:>7}",
        "half",
        "tested",
        "coupled?",
        "pr.0th",
        "pr.coup",
        "pr.tight",
        "retired",
        "split",
        "s.rot",
        "s.tr",
        "s.both",
        "s",
        "probe"
    );
    for d in ext.by_depth.iter().filter(|d| d.tested > 0) {
        println!(
            "{:>10.3e} {:>9} {:>9} {:>9} {:>9} {:>8} {:>8} {:>8} {:>7} {:>7} {:>7} {:>7.3} {:>7.3}",
            d.half,
            d.tested,
            d.coupled_depth,
            d.pruned_zeroth,
            d.pruned_coupled,
            d.pruned_tighten,
            d.retired,
            d.split,
            d.split_rotation,
            d.split_translation,
            d.split_both,
            d.seconds,
            d.probe_seconds
        );
    }
}

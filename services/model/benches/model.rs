//! Latency of the network on one core at 32 surrounding vehicles, v1, v2 and v3 side by side:
//! backbone, MPP, CMP and CMP limited to the monitor's 3 s (p50 / p99 over ≥ 200 runs after
//! warm-up), the MFLOP each pass performs (counted by the code: every GEMM plus the attention
//! kernels' per-edge work), the GFLOP/s it achieves, and faer's GEMM peak on the same shapes
//! measured in the same run.
//!
//! `cargo bench -p vigil-model --bench model [-- --runs N]`
//!
//! Weights: `config/model/` when it holds a checkpoint, else seeded random ones (the FLOPs do not
//! depend on the values). Scene: sample 0 of the committed parity fixture (a full scene, 33
//! slots), so the numbers are for the real neighbourhood structure.
//!
//! Efficiency = the pass's achieved GFLOP/s (its MFLOP ÷ its p50 time) ÷ the GEMM peak on the
//! pass's own GEMM shapes (their FLOPs ÷ their time in isolation, hot cache): 100 % would mean
//! the pass computes at the speed of its GEMMs at peak. The machine's peak (large square GEMMs)
//! is printed too.
//!
//! Latencies are wall-clock; next to them the thread's CPU time per run, which leaves out the time
//! other processes held the core (the bench machine is shared; on a dedicated core the two agree).
//! `--only backbone|cmp|mpp` loops one pass for a profiler; with `--features profile` it also
//! prints the decoder's phase timers.

use std::path::Path;
use std::time::Instant;

use vigil_interfaces::*;
use vigil_model::linalg::{self, Shape};
use vigil_model::weights::ModelConfig;
use vigil_model::{Decoded, Model, Weights, Workspace};

struct Pass {
    name: &'static str,
    times_ms: Vec<f64>,
    cpu_ms: Vec<f64>,
    flops: u64,
    kernel_flops: u64,
    shapes: Vec<Shape>,
}

fn pct_of(v: &[f64], p: f64) -> f64 {
    let mut t = v.to_vec();
    t.sort_by(f64::total_cmp);
    let i = ((t.len() as f64 - 1.0) * p).round() as usize;
    t[i]
}

impl Pass {
    /// Wall-clock percentile, ms.
    fn pct(&self, p: f64) -> f64 {
        pct_of(&self.times_ms, p)
    }
    /// Thread-CPU-time percentile, ms: excludes time the thread was descheduled (the bench
    /// machine is shared), so it is the latency on an otherwise idle core.
    fn cpu(&self, p: f64) -> f64 {
        pct_of(&self.cpu_ms, p)
    }
}

/// CPU time of this thread, seconds.
fn thread_cpu() -> f64 {
    vigil_interfaces::time::thread_cpu_ns() as f64 * 1e-9
}

/// Time `f` `runs` times after `warm` warm-up runs; also record the GEMMs of one run.
fn measure(name: &'static str, runs: usize, warm: usize, mut f: impl FnMut()) -> Pass {
    for _ in 0..warm {
        f();
    }
    linalg::reset_stats();
    f();
    let st = linalg::stats();
    let mut times_ms = Vec::with_capacity(runs);
    let mut cpu_ms = Vec::with_capacity(runs);
    for _ in 0..runs {
        let c = thread_cpu();
        let t = Instant::now();
        f();
        times_ms.push(t.elapsed().as_secs_f64() * 1e3);
        cpu_ms.push((thread_cpu() - c) * 1e3);
    }
    Pass {
        name,
        times_ms,
        cpu_ms,
        flops: st.flops,
        kernel_flops: st.kernel_flops,
        shapes: st.shapes().to_vec(),
    }
}

/// Run one pass `runs` times and nothing else (no GEMM calibration), for `perf record`.
fn profile(only: &str, runs: usize) {
    let (model, _) = setup_model();
    let input = &setup_scene()[0];
    let rollout = rollout();
    let mut ws = Workspace::new(&model);
    let mut feats = Box::new([0.0f32; SNAPSHOT_FEATURES]);
    let mut out = Decoded::boxed();
    model.backbone(input, &mut ws, &mut feats);
    let mut cpu = Vec::with_capacity(runs);
    vigil_model::prof::reset();
    let t = Instant::now();
    for _ in 0..runs {
        let c = thread_cpu();
        match only {
            "backbone" => model.backbone(input, &mut ws, &mut feats),
            "cmp" => model.decode_cmp(input, &feats, &rollout, &mut ws, &mut out),
            _ => model.decode_mpp(input, &feats, &mut ws, &mut out),
        }
        cpu.push((thread_cpu() - c) * 1e3);
    }
    println!(
        "{only}: {:.3} ms per run (wall mean); cpu min {:.3} p10 {:.3} p50 {:.3}",
        t.elapsed().as_secs_f64() * 1e3 / runs as f64,
        pct_of(&cpu, 0.0),
        pct_of(&cpu, 0.1),
        pct_of(&cpu, 0.5)
    );
    let tot: f64 = cpu.iter().sum::<f64>() * 1e-3;
    for (name, secs) in vigil_model::prof::totals() {
        println!(
            "  {name:<32} {:>7.3} ms/run  {:>5.1}%",
            secs * 1e3 / runs as f64,
            100.0 * secs / tot
        );
    }
}

fn setup_weights() -> (Weights, &'static str) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let cfg = root.join("../../config/model");
    if cfg.join("model.safetensors").exists() {
        (
            Weights::load(&cfg).expect("config/model"),
            "config/model (trained)",
        )
    } else {
        (Weights::random(1), "random (seed 1)")
    }
}

fn setup_model() -> (Model, &'static str) {
    let (w, which) = setup_weights();
    (Model::from_weights(&w).expect("weights"), which)
}

fn setup_scene_v2() -> Vec<Box<ModelInput>> {
    let fixture =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/random_v2/parity.safetensors");
    vigil_model::dataset::read_inputs(&fixture).unwrap_or_else(|e| panic!("scene: {e}"))
}

fn setup_scene() -> Vec<Box<ModelInput>> {
    let fixture =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/random/parity.safetensors");
    vigil_model::dataset::read_inputs(&fixture).unwrap_or_else(|e| panic!("scene: {e}"))
}

/// `input` with the route of the v2 feature rules: every second route point, at most
/// `features::ROUTE_V2` (the scene's route lane points are 2.5 m apart like the simulator's, and
/// it has no stop line).
fn with_v2_route(input: &ModelInput) -> Box<ModelInput> {
    let mut w = Box::new(*input);
    let n = input.num_route as usize;
    let kept: Vec<usize> = (0..n)
        .step_by(2)
        .take(vigil_model::features::ROUTE_V2)
        .collect();
    w.route_xy = [[0.0; 2]; MODEL_ROUTE];
    w.route_dir = [[0.0; 2]; MODEL_ROUTE];
    w.route_attr = [[0.0; ROUTE_ATTR]; MODEL_ROUTE];
    w.route_mask = [0.0; MODEL_ROUTE];
    for (r, &k) in kept.iter().enumerate() {
        w.route_xy[r] = input.route_xy[k];
        w.route_dir[r] = input.route_dir[k];
        w.route_attr[r] = input.route_attr[k];
        w.route_mask[r] = input.route_mask[k];
    }
    w.num_route = kept.len() as u32;
    w
}

/// `input` with 16 obstacles and every valid agent's `obs_index` full (4 obstacles each).
fn with_obstacles(input: &ModelInput) -> Box<ModelInput> {
    let mut w = Box::new(*input);
    for o in 0..MODEL_OBSTACLES {
        let a = 1 + o % (MODEL_AGENTS - 1);
        let p = input.agent_xy[a][HISTORY - 1];
        w.obs_xy[o] = [p[0] + 6.0, p[1] + 3.0];
        w.obs_yaw[o] = 0.3 * o as f32;
        w.obs_size[o] = [2.0, 1.0];
        w.obs_mask[o] = 1.0;
    }
    w.num_obstacles = MODEL_OBSTACLES as u32;
    for i in 0..MODEL_AGENTS {
        if input.agent_mask[i] != 0.0 {
            for k in 0..K_OBS {
                w.obs_index[i][k] = ((i + 3 * k) % MODEL_OBSTACLES) as i32;
            }
        }
    }
    w
}

/// A plausible ego plan: 12 m/s straight ahead, in the ego frame.
fn rollout() -> [[f32; 2]; HORIZON] {
    let mut rollout = [[0.0f32; 2]; HORIZON];
    for (t, r) in rollout.iter_mut().enumerate() {
        *r = [(t + 1) as f32 * 1.2, 0.0];
    }
    rollout
}

/// One model version's passes on its scene.
struct Version {
    label: &'static str,
    passes: Vec<Pass>,
}

fn run_version(
    label: &'static str,
    model: &Model,
    input: &ModelInput,
    runs: usize,
    rollout: &[[f32; 2]; HORIZON],
) -> Version {
    let mut ws = Workspace::new(model);
    let mut feats = Box::new([0.0f32; SNAPSHOT_FEATURES]);
    let mut out = Decoded::boxed();
    model.backbone(input, &mut ws, &mut feats);
    let bb = measure("backbone", runs, 30, || {
        model.backbone(input, &mut ws, &mut feats)
    });
    let mpp = measure("mpp", runs, 10, || {
        model.decode_mpp(input, &feats, &mut ws, &mut out)
    });
    let cmp = measure("cmp", runs, 10, || {
        model.decode_cmp(input, &feats, rollout, &mut ws, &mut out)
    });
    let cmp3 = measure("cmp@3s", runs, 10, || {
        model.decode_cmp_chunks(input, &feats, rollout, 6, &mut ws, &mut out)
    });
    // Worst case for the decoder: every agent next to 4 obstacles.
    let worst = with_obstacles(input);
    let mut wfeats = Box::new([0.0f32; SNAPSHOT_FEATURES]);
    model.backbone(&worst, &mut ws, &mut wfeats);
    let mpp_w = measure("mpp+obs", runs / 2, 5, || {
        model.decode_mpp(&worst, &wfeats, &mut ws, &mut out)
    });
    let cmp_w = measure("cmp+obs", runs / 2, 5, || {
        model.decode_cmp(&worst, &wfeats, rollout, &mut ws, &mut out)
    });
    Version {
        label,
        passes: vec![bb, mpp, cmp, cmp3, mpp_w, cmp_w],
    }
}

fn main() {
    let mut runs = 300usize;
    let args: Vec<String> = std::env::args().collect();
    if let Some(i) = args.iter().position(|a| a == "--runs") {
        runs = args.get(i + 1).and_then(|v| v.parse().ok()).unwrap_or(runs);
    }
    // `--only mpp` (or backbone, cmp): loop that pass alone, for a profiler.
    if let Some(i) = args.iter().position(|a| a == "--only") {
        let only = args.get(i + 1).cloned().unwrap_or_default();
        return profile(&only, runs);
    }
    let (weights, which) = setup_weights();
    let v1 = Model::from_weights(&weights).expect("v1");
    let mut w2 = weights.clone();
    let mut cfg = ModelConfig::v2();
    cfg.train = w2.config.train.clone();
    w2.config = cfg;
    let v2 = Model::from_weights(&w2).expect("v2");
    // The setting `tools/train/reproduce.sh` trains: v2 with the ego's first 4 neighbours decoded.
    let mut w2n4 = w2.clone();
    w2n4.config.decode_neighbours = 4;
    let v2n4 = Model::from_weights(&w2n4).expect("v2n4");
    let mut w3 = weights.clone();
    let mut cfg = ModelConfig::v3();
    cfg.train = w3.config.train.clone();
    w3.config = cfg;
    let v3 = Model::from_weights(&w3).expect("v3");
    let scene_v1 = &setup_scene()[0];
    let scene_v2 = &setup_scene_v2()[0];
    let scene_v3 = &with_v2_route(scene_v2);
    let svs = scene_v1
        .agent_mask
        .iter()
        .skip(1)
        .filter(|m| **m != 0.0)
        .count();
    let rollout = rollout();
    let load0 = loadavg();
    println!(
        "vigil-model bench: weights {which}, {svs} SVs ({} slots), one core, {runs} runs; \
         v1 = sv_chunks 16, every SV decoded; v2 = sv_chunks 6, the ego's {} neighbours decoded (v2n4: its first 4); \
         v3 = sv_chunks 16, the ego's neighbours, the v2 feature route ({} of {} route points) \
         (same weights; v2/v3 scene featurised with the v2 ego ranking); load average {load0:.2}",
        scene_v1.num_agents,
        scene_v2.aa_index[0].iter().filter(|&&j| j > 0).count(),
        scene_v3.num_route,
        scene_v2.num_route
    );
    let versions = [
        run_version("v1", &v1, scene_v1, runs, &rollout),
        run_version("v2", &v2, scene_v2, runs, &rollout),
        run_version("v2n4", &v2n4, scene_v2, runs, &rollout),
        run_version("v3", &v3, scene_v3, runs, &rollout),
    ];
    let peak_machine = linalg::gemm_peak_gflops();
    println!(
        "{:<4} {:<9} {:>8} {:>8} {:>9} {:>8} {:>8} {:>8} {:>9} {:>10} {:>6}",
        "ver",
        "pass",
        "p50 ms",
        "p99 ms",
        "cpu p50",
        "MFLOP",
        "gemm MF",
        "kern MF",
        "GFLOP/s",
        "peak GF/s",
        "eff %"
    );
    let mut rows = Vec::new();
    for v in &versions {
        for p in &v.passes {
            // GEMM peak on the pass's own shapes: their FLOPs / their time in isolation.
            let peak_s: f64 = p
                .shapes
                .iter()
                .map(|s| linalg::gemm_seconds(s) * s.count as f64)
                .sum();
            let peak = if peak_s > 0.0 {
                p.flops as f64 / peak_s / 1e9
            } else {
                0.0
            };
            let total = p.flops + p.kernel_flops;
            let p50 = p.pct(0.5);
            let achieved = total as f64 / (p50 * 1e-3) / 1e9;
            let eff = if peak > 0.0 { achieved / peak } else { 0.0 };
            println!(
                "{:<4} {:<9} {:>8.3} {:>8.3} {:>9.3} {:>8.2} {:>8.2} {:>8.2} {:>9.2} {:>10.1} {:>5.1}%",
                v.label,
                p.name,
                p50,
                p.pct(0.99),
                p.cpu(0.5),
                total as f64 / 1e6,
                p.flops as f64 / 1e6,
                p.kernel_flops as f64 / 1e6,
                achieved,
                peak,
                100.0 * eff
            );
            if std::env::var_os("VIGIL_BENCH_SHAPES").is_some() {
                let mut sh = p.shapes.clone();
                sh.sort_by_key(|s| std::cmp::Reverse(s.flops() * s.count as u64));
                for s in sh {
                    let t = linalg::gemm_seconds(&s);
                    println!(
                        "    {:>5}x{:<4}x{:<4} ×{:<4} {:>7.2} MFLOP  {:>6.1} GF/s  {:>7.3} ms",
                        s.m,
                        s.k,
                        s.n,
                        s.count,
                        (s.flops() * s.count as u64) as f64 / 1e6,
                        s.flops() as f64 / t / 1e9,
                        t * s.count as f64 * 1e3
                    );
                }
            }
            rows.push((v.label, p.name, p50, total, eff));
        }
    }
    let find = |l: &str, n: &str| rows.iter().find(|r| r.0 == l && r.1 == n).unwrap();
    println!(
        "machine GEMM peak (faer, one core, best of 128³/256³/384³): {peak_machine:.1} GFLOP/s"
    );
    for ver in ["v2", "v2n4", "v3"] {
        for n in ["mpp", "cmp", "cmp@3s"] {
            let (a, b) = (find("v1", n), find(ver, n));
            println!(
                "{n}: {ver}/v1 MFLOP {:.3} ({:.2} / {:.2}), p50 time {:.3} ({:.3} / {:.3} ms)",
                b.3 as f64 / a.3 as f64,
                b.3 as f64 / 1e6,
                a.3 as f64 / 1e6,
                b.2 / a.2,
                b.2,
                a.2
            );
        }
        let (a, b) = (find("v1", "cmp"), find(ver, "cmp@3s"));
        println!(
            "monitor CMP: {ver} cmp@3s / v1 cmp MFLOP {:.3}, time {:.3}",
            b.3 as f64 / a.3 as f64,
            b.2 / a.2
        );
    }
    for ver in ["v3", "v2n4"] {
        println!(
            "targets: {ver} MPP / v1 MPP MFLOP {:.3} (≤ 0.5), {ver} cmp@3s / v1 CMP MFLOP {:.3} (≤ 0.25)",
            find(ver, "mpp").3 as f64 / find("v1", "mpp").3 as f64,
            find(ver, "cmp@3s").3 as f64 / find("v1", "cmp").3 as f64
        );
    }
    let load1 = loadavg();
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    if load0.max(load1) > cores as f64 * 0.75 {
        println!(
            "note: load average {load0:.2} → {load1:.2} on {cores} cores while measuring: wall-clock \
             figures include time other processes held this core; `cpu p50` is the thread's CPU time"
        );
    }
    for v in &versions {
        let p: Vec<String> = v
            .passes
            .iter()
            .take(4)
            .map(|p| format!("{}_p50_ms: {:.3}", p.name, p.pct(0.5)))
            .collect();
        println!("{} {}", v.label, p.join("  "));
    }
}

fn loadavg() -> f64 {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|l| l.split_whitespace().next().and_then(|v| v.parse().ok()))
        .unwrap_or(0.0)
}

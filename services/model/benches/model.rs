//! Latency of the network on one core at 32 surrounding vehicles: backbone, MPP and CMP decode
//! (p50 / p99 over ≥ 200 runs after warm-up), the GFLOP/s of the GEMMs they issue, and faer's
//! GEMM throughput on the same shapes measured in the same run.
//!
//! `cargo bench -p vigil-model --bench model [-- --runs N]`
//!
//! Weights: `config/model/` when it holds a checkpoint, else seeded random ones (the FLOPs do not
//! depend on the values). Scene: sample 0 of the committed parity fixture (a full scene, 33
//! slots), so the numbers are for the real neighbourhood structure.
//!
//! `gemm_efficiency` = (time the issued GEMMs take at faer's isolated, hot-cache speed) ÷ (time
//! of the whole pass): 1.0 would mean the pass is nothing but GEMMs at peak.
//!
//! Latencies are wall-clock; next to them the thread's CPU time per run, which leaves out the time
//! other processes held the core (the bench machine is shared; on a dedicated core the two agree).
//! `--only backbone|cmp|mpp` loops one pass for a profiler; with `--features profile` it also
//! prints the decoder's phase timers.

use std::path::Path;
use std::time::Instant;

use vigil_interfaces::*;
use vigil_model::linalg::{self, Shape};
use vigil_model::{Decoded, Model, Weights, Workspace};

struct Pass {
    name: &'static str,
    times_ms: Vec<f64>,
    cpu_ms: Vec<f64>,
    flops: u64,
    calls: u64,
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
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: a valid timespec out-pointer and a clock id of this platform.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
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
        calls: st.calls,
        shapes: st.shapes().to_vec(),
    }
}

/// Best time of one GEMM of shape (m, k, n) in isolation, hot cache, the forward pass's layout
/// (row-major x and y, W `[n][k]`), in seconds.
fn gemm_time(s: &Shape) -> f64 {
    let (m, k, n) = (s.m as usize, s.k as usize, s.n as usize);
    let x: Vec<f32> = (0..m * k)
        .map(|i| ((i * 7919) % 13) as f32 * 0.1 - 0.6)
        .collect();
    let w: Vec<f32> = (0..n * k)
        .map(|i| ((i * 104729) % 11) as f32 * 0.1 - 0.5)
        .collect();
    let mut y = vec![0.0f32; m * n];
    let reps = (2e7 / (2.0 * (m * k * n) as f64)).clamp(20.0, 20000.0) as usize;
    let mut best = f64::MAX;
    for _ in 0..7 {
        let t = Instant::now();
        for _ in 0..reps {
            linalg::xwt(&mut y, n, &x, k, &w, k, m, k, n, false);
        }
        best = best.min(t.elapsed().as_secs_f64() / reps as f64);
    }
    std::hint::black_box(&y);
    best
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

fn setup_model() -> (Model, &'static str) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let cfg = root.join("../../config/model");
    if cfg.join("model.safetensors").exists() {
        (
            Model::load(&cfg).expect("config/model"),
            "config/model (trained)",
        )
    } else {
        (
            Model::from_weights(&Weights::random(1)).expect("random weights"),
            "random (seed 1)",
        )
    }
}

fn setup_scene() -> Vec<Box<ModelInput>> {
    let fixture =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/random/parity.safetensors");
    vigil_model::dataset::read_inputs(&fixture).unwrap_or_else(|e| panic!("scene: {e}"))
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
    let (model, which) = setup_model();
    let inputs = setup_scene();
    let input = &inputs[0];
    let svs = input
        .agent_mask
        .iter()
        .skip(1)
        .filter(|m| **m != 0.0)
        .count();
    let rollout = rollout();

    let mut ws = Workspace::new(&model);
    let mut feats = Box::new([0.0f32; SNAPSHOT_FEATURES]);
    let mut out = Decoded::boxed();
    model.backbone(input, &mut ws, &mut feats);

    println!(
        "vigil-model bench: weights {which}, {svs} SVs ({} slots), one core, {runs} runs",
        input.num_agents
    );
    let bb = measure("backbone", runs, 30, || {
        model.backbone(input, &mut ws, &mut feats)
    });
    let cmp = measure("cmp", runs, 10, || {
        model.decode_cmp(input, &feats, &rollout, &mut ws, &mut out)
    });
    let mpp = measure("mpp", runs, 10, || {
        model.decode_mpp(input, &feats, &mut ws, &mut out)
    });
    // Worst case for the decoder: the same scene with every agent next to 4 obstacles (the
    // fixture scene has none, so its obstacle attention is empty).
    let worst = with_obstacles(input);
    let mut wfeats = Box::new([0.0f32; SNAPSHOT_FEATURES]);
    model.backbone(&worst, &mut ws, &mut wfeats);
    let cmp_w = measure("cmp+obs", runs / 2, 5, || {
        model.decode_cmp(&worst, &wfeats, &rollout, &mut ws, &mut out)
    });
    let mpp_w = measure("mpp+obs", runs / 2, 5, || {
        model.decode_mpp(&worst, &wfeats, &mut ws, &mut out)
    });

    println!(
        "{:<9} {:>8} {:>8} {:>8} {:>9} {:>9} {:>6} {:>8} {:>9} {:>10} {:>7}",
        "pass",
        "p50 ms",
        "p99 ms",
        "min ms",
        "cpu p50",
        "cpu p99",
        "gemms",
        "MFLOP",
        "GFLOP/s",
        "peak GF/s",
        "gemm %"
    );
    let mut tot_p50 = 0.0;
    let mut tot_peak = 0.0;
    let all = [bb, cmp, mpp];
    let extra = [cmp_w, mpp_w];
    for (i, p) in all.iter().chain(extra.iter()).enumerate() {
        let in_total = i < 3;
        let peak_s: f64 = p.shapes.iter().map(|s| gemm_time(s) * s.count as f64).sum();
        let p50 = p.pct(0.5);
        let achieved = p.flops as f64 / (p50 * 1e-3) / 1e9;
        let peak = p.flops as f64 / peak_s / 1e9;
        if in_total {
            tot_p50 += p50;
            tot_peak += peak_s * 1e3;
        }
        println!(
            "{:<9} {:>8.3} {:>8.3} {:>8.3} {:>9.3} {:>9.3} {:>6} {:>8.1} {:>9.1} {:>10.1} {:>6.0}%",
            p.name,
            p50,
            p.pct(0.99),
            p.pct(0.0),
            p.cpu(0.5),
            p.cpu(0.99),
            p.calls,
            p.flops as f64 / 1e6,
            achieved,
            peak,
            100.0 * peak_s * 1e3 / p50
        );
        if std::env::var_os("VIGIL_BENCH_SHAPES").is_some() {
            let mut sh = p.shapes.clone();
            sh.sort_by_key(|s| std::cmp::Reverse(s.flops() * s.count as u64));
            for s in sh {
                let t = gemm_time(&s);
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
    }
    let [bb, cmp, mpp] = &all;
    let load: f64 = std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|l| l.split_whitespace().next().and_then(|v| v.parse().ok()))
        .unwrap_or(0.0);
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let cpu_total = bb.cpu(0.5) + cmp.cpu(0.5) + mpp.cpu(0.5);
    println!(
        "cpu-time p50 (ms; the thread's CPU time, without the time it was descheduled): backbone {:.3}  cmp {:.3}  mpp {:.3}  gemm_efficiency {:.2}",
        bb.cpu(0.5),
        cmp.cpu(0.5),
        mpp.cpu(0.5),
        tot_peak / cpu_total
    );
    if load > cores as f64 * 0.75 {
        println!(
            "note: load average {load:.2} on {cores} cores while measuring: the wall-clock figures include time \
             other processes held this core; the cpu-time line above is the undisturbed latency"
        );
    }
    println!(
        "backbone_p50_ms: {:.3}  cmp_p50_ms: {:.3}  mpp_p50_ms: {:.3}  gemm_efficiency: {:.2}",
        bb.pct(0.5),
        cmp.pct(0.5),
        mpp.pct(0.5),
        tot_peak / tot_p50
    );
}

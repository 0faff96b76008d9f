//! The service configuration: TOML, typed with serde, validated on load.
//!
//! Unknown keys are errors (a typo must not silently fall back to a default). Every error names
//! the dotted key (`scheduling.t_plan`) and the reason. Values may be overridden from the
//! command line as `--set key=value`; the IPC prefix also from `VIGIL_IPC_PREFIX`.
//! Precedence: file < environment < `--set`.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Errors while loading a config; each names the file or key.
#[derive(Debug, Error)]
pub enum ConfigError {
    #[error("reading config {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("config {path} is not valid TOML: {message}")]
    Syntax { path: PathBuf, message: String },
    #[error("config key `{key}`: {message}")]
    Key { key: String, message: String },
    #[error("config key `{key}` = {value}: {reason}")]
    Invalid {
        key: String,
        value: String,
        reason: String,
    },
    #[error("--set {arg:?}: {reason}")]
    BadOverride { arg: String, reason: String },
}

/// Scheduling mode of the supervisor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SchedulingMode {
    /// The paper's framework: replan every `t_plan`, or when the monitor sees danger, the ego
    /// deviates, or the plan fails validation.
    Adaptive,
    /// The baseline: replan every tick, no monitor.
    Fixed,
}

/// Which prediction the monitor checks the plan against.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MonitorPrediction {
    /// Conditional motion prediction: the ego rollout fixed to the active plan.
    Cmp,
    /// Unconditioned joint prediction (the paper's PreType ablation).
    Mpp,
}

/// How the planner chooses among its candidates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PlannerSelection {
    /// The paper's rule: the network's most confident mode penalised by time to collision,
    /// `p_k − α·𝟙(min_i τ_ik < τ0)`, then shaped (kept for the ablation).
    Paper,
    /// Every candidate (network modes and route-following rule candidates) shaped first,
    /// gated on drivable area, obstacles and collisions with the predictions and a
    /// constant-velocity forecast, and scored (`services/planner/src/guarded.rs`).
    Guarded,
}

/// Log settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LogConfig {
    /// `tracing` filter directive (`RUST_LOG` wins when set), e.g. `info` or `vigil_supervisor=debug`.
    pub level: String,
}

/// IPC settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IpcConfig {
    /// Prefix of every service name and of iceoryx2's `global.prefix`.
    pub prefix: String,
}

/// The adaptive scheduler.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SchedulingConfig {
    pub mode: SchedulingMode,
    /// Safety-monitor period (one tick), seconds.
    pub t_safe: f64,
    /// Planning period, seconds; a whole multiple of `t_safe`.
    pub t_plan: f64,
    /// Lateral distance of the ego from the active trajectory that triggers a replan, metres.
    pub max_deviation: f64,
    /// Heading difference from the active trajectory that triggers a replan, radians.
    pub max_heading_deviation: f64,
    /// How far scene time may run ahead of the encoder's own clock of the scenes' arrival, ms
    /// (a racing source clock, a burst of future-dated scenes); 0 turns the check off, as
    /// lockstep simulation (faster than real time) must.
    pub max_clock_lead_ms: u64,
}

/// The MPP planner.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlannerConfig {
    /// `paper` or `guarded`.
    pub selection: PlannerSelection,
    /// TTC penalty α in `p̂_k = p_k − α·𝟙(min_i τ_ik < τ0)` (paper).
    pub alpha: f64,
    /// TTC threshold τ0, seconds (paper).
    pub tau0: f64,
    /// Seconds of each ego mode checked for time to collision (paper).
    pub ttc_horizon: f64,
    /// Seconds of each candidate the hard gates check (guarded).
    pub gate_horizon: f64,
    /// Seconds of each candidate checked against the constant-velocity forecast (guarded).
    pub cv_horizon: f64,
    /// Predicted SV modes at least this likely are collision gates (guarded).
    pub mode_floor: f64,
}

/// The CMP safety monitor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MonitorConfig {
    /// Under `adaptive`: whether the supervisor runs the safety monitor at all. `false` is the
    /// paper's "without the safety monitor" ablation (Fig. 4): replans only on cycle end,
    /// deviation or an invalid plan, and a plan needs no confirmation.
    pub enabled: bool,
    pub prediction: MonitorPrediction,
    /// Danger when the predicted time to collision along the plan falls below this, seconds.
    pub ttc_threshold: f64,
    /// Seconds of the plan checked for overlap with the predictions.
    pub horizon: f64,
    /// Danger when less than this many seconds of plan remain.
    pub min_remaining: f64,
    /// Lateral margin beyond the lane edge still counted as drivable, metres.
    pub offroad_margin: f64,
}

/// Wall-clock deadlines, measured from the tick's release (the scene's publication).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
/// Every deadline is an absolute wall time after the tick's release (the scene's `Source`
/// stamp), so a late encoder eats into the monitor's and the planner's time: lateness is
/// measured, not only execution time.
pub struct DeadlineConfig {
    /// The tick's snapshot, ms after the release.
    pub snapshot_ms: u64,
    /// The monitor's verdict on it, ms after the release.
    pub verdict_ms: u64,
    /// A plan requested in the tick, ms after the release.
    pub plan_ms: u64,
    /// No scene for this long after a tick: the source is silent and the supervisor publishes
    /// stops on its own, ms; 0 turns it off, as lockstep simulation must (a descheduled
    /// simulator is not a silent source, and wall time must not decide a lockstep result).
    pub source_silence_ms: u64,
}

/// Worker supervision.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WatchdogConfig {
    /// A worker that has spoken once and then stays silent this long is declared hung, ms.
    pub heartbeat_timeout_ms: u64,
    /// Period of each worker's heartbeat, ms.
    pub heartbeat_period_ms: u64,
    /// A starting worker must speak within this, ms.
    pub startup_timeout_ms: u64,
    /// First restart delay, doubled per consecutive failure, ms.
    pub restart_backoff_ms: u64,
    /// Ceiling of the restart delay, ms.
    pub restart_backoff_max_ms: u64,
    /// Consecutive restarts of one worker after which the supervisor gives up on it.
    pub restart_limit: u32,
    /// A worker that has run this long since it first spoke forgets its failures, ms: the
    /// restart limit stops a crash loop (a worker that cannot come up, or fails again at once),
    /// not a worker that served and later met an unrelated fault.
    pub forgive_after_ms: u64,
    /// … or once it has published this many outputs since it started (0: off): a worker that
    /// served is not in a crash loop, however fast the ticks come (lockstep, a campaign).
    pub forgive_after_outputs: u64,
    /// Keep a warm standby of each worker (model loaded, ports open, publishing nothing): a
    /// failed worker is replaced by promoting it, at once and without backoff, and a new
    /// standby starts in the background. Off: a failed worker is restarted after the backoff.
    pub standby: bool,
    /// A worker given up is tried again this long after, ms (0: never, the stack stays
    /// degraded until it is stopped). Once the new process has been healthy for
    /// `forgive_after_ms` (or `forgive_after_outputs`), the stack plans again.
    pub retry_given_up_ms: u64,
}

/// The minimal-risk manoeuvre.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FallbackConfig {
    /// Deceleration of the comfortable stop, m/s² (positive).
    pub comfort_decel: f64,
    /// Deceleration of the emergency stop, m/s² (positive).
    pub emergency_decel: f64,
    /// Escalate to the emergency stop when a collision is predicted within this, seconds.
    pub emergency_ttc: f64,
    /// Keep a plan the monitor has not confirmed (missed verdicts, rejected scenes, a new plan
    /// not yet judged) at most this long after its adoption or its last `Safe` verdict, ms; then
    /// stop. No plan is adopted while the monitor has been silent this long.
    pub max_unconfirmed_ms: u64,
    /// Consecutive `Danger` verdicts on fresh plans after which the vehicle stops (and only
    /// plans again from standstill).
    pub max_danger_replans: u32,
    /// The supervisor's own network-free check before adopting a plan (observed agents at
    /// constant velocity, lanes, obstacles). Off only for reproducing the paper's tables.
    pub precheck: bool,
    /// Seconds of a new trajectory the pre-adoption check judges against lanes and obstacles.
    pub precheck_horizon: f64,
    /// Seconds of it judged against the observed agents at constant velocity.
    pub precheck_cv: f64,
    /// The supervisor's own watch of the followed plan at every tick, beside the monitor: the
    /// observed agents ahead at constant velocity over `watch_cv` seconds. A conflict counts
    /// as a `Danger` the monitor's `Safe` cannot clear (so one wrong network, or a monitor
    /// stuck at `Safe`, does not drive the vehicle into what it can see).
    pub watch: bool,
    /// Seconds of the followed trajectory the watch judges.
    pub watch_cv: f64,
    /// An agent seen within this of the ego in the last scene and missing from this one (not
    /// out of range, not crowded out by the capacity) is lost, metres: perception dropped a
    /// track. 0 turns it off.
    pub lost_radius: f64,
    /// A lost agent is kept at constant velocity from where it was last seen for the
    /// supervisor's own checks (the watch and the pre-adoption check) this long, ms, or until
    /// it is seen again.
    pub lost_keep_ms: u64,
}

/// Kinematic limits a plan must respect to be accepted.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LimitsConfig {
    pub max_speed: f64,
    pub max_accel: f64,
    /// Positive number: the strongest braking accepted, m/s².
    pub max_decel: f64,
    pub max_lat_accel: f64,
    pub max_curvature: f64,
    pub max_jerk: f64,
    /// The plan's first point must lie within this of the ego, metres.
    pub start_tolerance: f64,
}

/// The network.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ModelConfig {
    /// Directory holding `model.json` and `model.safetensors`; relative paths are relative to
    /// the config file's directory.
    pub path: PathBuf,
}

/// Real-time placement of the stack's processes (`vigil run --rt`).
///
/// Enabled, each process pins itself to its role's core when it starts: the encoder, the
/// monitor and the supervisor on the first core the process may use, the planner on the last,
/// so a replan never competes with the monitor's check on a tick that needs both (on one core
/// everything shares it). With `priority` > 0 each also asks for `SCHED_FIFO` at that priority;
/// without the capability (root or `CAP_SYS_NICE`) it says so once and keeps the normal
/// scheduler — the placement still holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RealtimeConfig {
    pub enabled: bool,
    /// `SCHED_FIFO` priority (1–99), or 0 for the normal scheduler.
    pub priority: u8,
}

impl Default for RealtimeConfig {
    fn default() -> Self {
        Self {
            enabled: false,
            priority: 50,
        }
    }
}

/// The whole configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    pub log: LogConfig,
    pub ipc: IpcConfig,
    pub scheduling: SchedulingConfig,
    pub planner: PlannerConfig,
    pub monitor: MonitorConfig,
    pub deadline: DeadlineConfig,
    pub watchdog: WatchdogConfig,
    pub fallback: FallbackConfig,
    pub limits: LimitsConfig,
    pub model: ModelConfig,
    pub realtime: RealtimeConfig,
}

impl Default for LogConfig {
    fn default() -> Self {
        Self {
            level: "info".into(),
        }
    }
}
impl Default for IpcConfig {
    fn default() -> Self {
        Self {
            prefix: "vigil".into(),
        }
    }
}
impl Default for SchedulingConfig {
    fn default() -> Self {
        Self {
            mode: SchedulingMode::Adaptive,
            t_safe: 0.1,
            t_plan: 2.0,
            max_deviation: 1.0,
            max_heading_deviation: 0.35,
            max_clock_lead_ms: 1000,
        }
    }
}
impl Default for PlannerConfig {
    fn default() -> Self {
        Self {
            selection: PlannerSelection::Guarded,
            alpha: 10.0,
            tau0: 1.5,
            ttc_horizon: 3.0,
            gate_horizon: 4.0,
            cv_horizon: 2.0,
            mode_floor: 0.1,
        }
    }
}
impl Default for MonitorConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            prediction: MonitorPrediction::Cmp,
            ttc_threshold: 1.0,
            horizon: 3.0,
            min_remaining: 3.0,
            offroad_margin: 0.3,
        }
    }
}
impl Default for DeadlineConfig {
    fn default() -> Self {
        Self {
            snapshot_ms: 30,
            verdict_ms: 40,
            plan_ms: 60,
            source_silence_ms: 300,
        }
    }
}
impl Default for WatchdogConfig {
    fn default() -> Self {
        Self {
            heartbeat_timeout_ms: 300,
            heartbeat_period_ms: 50,
            startup_timeout_ms: 20_000,
            restart_backoff_ms: 100,
            restart_backoff_max_ms: 5_000,
            restart_limit: 5,
            forgive_after_ms: 2_000,
            forgive_after_outputs: 20,
            standby: true,
            retry_given_up_ms: 10_000,
        }
    }
}
impl Default for FallbackConfig {
    fn default() -> Self {
        Self {
            comfort_decel: 2.5,
            emergency_decel: 7.0,
            emergency_ttc: 1.5,
            max_unconfirmed_ms: 500,
            max_danger_replans: 3,
            precheck: true,
            precheck_horizon: 3.0,
            precheck_cv: 1.5,
            watch: true,
            watch_cv: 1.0,
            lost_radius: 40.0,
            lost_keep_ms: 1500,
        }
    }
}
impl Default for LimitsConfig {
    fn default() -> Self {
        Self {
            max_speed: 40.0,
            max_accel: 4.0,
            max_decel: 9.0,
            max_lat_accel: 8.0,
            max_curvature: 0.35,
            max_jerk: 30.0,
            start_tolerance: 2.0,
        }
    }
}
impl Default for ModelConfig {
    fn default() -> Self {
        Self {
            path: PathBuf::from("model"),
        }
    }
}

impl Config {
    /// Load `path`, apply the environment and `overrides` (`key=value`), validate.
    pub fn load(path: &Path, overrides: &[String]) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            path: path.into(),
            source,
        })?;
        let mut cfg = Self::from_toml_str(&text, path, overrides)?;
        let base = path.parent().unwrap_or(Path::new("."));
        if cfg.model.path.is_relative() {
            cfg.model.path = base.join(&cfg.model.path);
        }
        Ok(cfg)
    }

    /// Parse `text` (named `origin` in errors), apply the environment and `overrides`, validate.
    /// Relative paths are left as written.
    pub fn from_toml_str(
        text: &str,
        origin: &Path,
        overrides: &[String],
    ) -> Result<Self, ConfigError> {
        let mut table: toml::Table =
            text.parse()
                .map_err(|e: toml::de::Error| ConfigError::Syntax {
                    path: origin.into(),
                    message: e.message().to_string(),
                })?;
        if let Ok(p) = std::env::var(crate::ipc::PREFIX_ENV) {
            set_key(&mut table, "ipc.prefix", toml::Value::String(p)).map_err(|reason| {
                ConfigError::BadOverride {
                    arg: format!("{}=…", crate::ipc::PREFIX_ENV),
                    reason,
                }
            })?;
        }
        for arg in overrides {
            let (key, value) = arg
                .split_once('=')
                .ok_or_else(|| ConfigError::BadOverride {
                    arg: arg.clone(),
                    reason: "expected key=value".into(),
                })?;
            set_key(&mut table, key.trim(), parse_value(value.trim())).map_err(|reason| {
                ConfigError::BadOverride {
                    arg: arg.clone(),
                    reason,
                }
            })?;
        }
        let cfg: Config =
            serde_path_to_error::deserialize(toml::Value::Table(table)).map_err(|e| {
                let path = e.path().to_string();
                let inner = e.into_inner();
                let msg = inner.message().to_string();
                // For an unknown field serde reports the enclosing table; name the key itself.
                let key = match msg
                    .strip_prefix("unknown field `")
                    .and_then(|r| r.split('`').next())
                {
                    Some(field) if path == "." || path.is_empty() => field.to_string(),
                    // Some versions name the field in the path already.
                    Some(field) if path == field || path.ends_with(&format!(".{field}")) => path,
                    Some(field) => format!("{path}.{field}"),
                    None => path,
                };
                ConfigError::Key { key, message: msg }
            })?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Check ranges and relations between keys.
    pub fn validate(&self) -> Result<(), ConfigError> {
        fn bad<T: core::fmt::Display>(
            key: &str,
            value: T,
            reason: &str,
        ) -> Result<(), ConfigError> {
            Err(ConfigError::Invalid {
                key: key.into(),
                value: value.to_string(),
                reason: reason.into(),
            })
        }
        fn positive(key: &str, v: f64) -> Result<(), ConfigError> {
            if !(v.is_finite() && v > 0.0) {
                return bad(key, v, "must be a positive number");
            }
            Ok(())
        }
        fn non_negative(key: &str, v: f64) -> Result<(), ConfigError> {
            if !(v.is_finite() && v >= 0.0) {
                return bad(key, v, "must be a non-negative number");
            }
            Ok(())
        }
        fn in_range(key: &str, v: f64, lo: f64, hi: f64) -> Result<(), ConfigError> {
            if !(v.is_finite() && v >= lo && v <= hi) {
                return bad(key, v, &format!("must lie in [{lo}, {hi}]"));
            }
            Ok(())
        }
        fn ms(key: &str, v: u64, lo: u64, hi: u64) -> Result<(), ConfigError> {
            if v < lo || v > hi {
                return bad(key, v, &format!("must lie in [{lo}, {hi}] ms"));
            }
            Ok(())
        }
        if let Err(crate::ipc::IpcError::BadPrefix { reason, .. }) =
            crate::ipc::validate_prefix(&self.ipc.prefix)
        {
            return bad("ipc.prefix", format!("{:?}", self.ipc.prefix), reason);
        }
        if tracing_level_ok(&self.log.level).is_err() {
            return bad(
                "log.level",
                &self.log.level,
                "not a tracing filter (e.g. info, debug, vigil_supervisor=trace)",
            );
        }
        let s = &self.scheduling;
        in_range("scheduling.t_safe", s.t_safe, 0.01, 1.0)?;
        in_range("scheduling.t_plan", s.t_plan, 0.01, 8.0)?;
        let n = s.t_plan / s.t_safe;
        if (n - n.round()).abs() > 1e-6 || n.round() < 1.0 {
            return bad(
                "scheduling.t_plan",
                s.t_plan,
                &format!("must be a whole multiple n·t_safe (t_safe = {})", s.t_safe),
            );
        }
        positive("scheduling.max_deviation", s.max_deviation)?;
        positive("scheduling.max_heading_deviation", s.max_heading_deviation)?;
        if s.max_clock_lead_ms != 0 && (s.max_clock_lead_ms as f64) < s.t_safe * 1000.0 {
            return bad(
                "scheduling.max_clock_lead_ms",
                s.max_clock_lead_ms,
                &format!(
                    "must be 0 (off) or at least one tick (t_safe = {} s)",
                    s.t_safe
                ),
            );
        }
        ms(
            "scheduling.max_clock_lead_ms",
            s.max_clock_lead_ms,
            0,
            60_000,
        )?;
        in_range("planner.alpha", self.planner.alpha, 0.0, 1e6)?;
        in_range("planner.tau0", self.planner.tau0, 0.0, 10.0)?;
        in_range("planner.ttc_horizon", self.planner.ttc_horizon, 0.1, 8.0)?;
        in_range("planner.gate_horizon", self.planner.gate_horizon, 0.5, 8.0)?;
        in_range("planner.cv_horizon", self.planner.cv_horizon, 0.0, 8.0)?;
        in_range("planner.mode_floor", self.planner.mode_floor, 0.0, 1.0)?;
        in_range(
            "monitor.ttc_threshold",
            self.monitor.ttc_threshold,
            0.0,
            10.0,
        )?;
        in_range("monitor.horizon", self.monitor.horizon, 0.1, 8.0)?;
        in_range(
            "monitor.min_remaining",
            self.monitor.min_remaining,
            0.0,
            8.0,
        )?;
        non_negative("monitor.offroad_margin", self.monitor.offroad_margin)?;
        ms("deadline.snapshot_ms", self.deadline.snapshot_ms, 1, 10_000)?;
        ms("deadline.verdict_ms", self.deadline.verdict_ms, 1, 10_000)?;
        ms("deadline.plan_ms", self.deadline.plan_ms, 1, 10_000)?;
        let silence = self.deadline.source_silence_ms;
        if silence != 0 && (silence as f64) < 2.0 * self.scheduling.t_safe * 1000.0 {
            return bad(
                "deadline.source_silence_ms",
                silence,
                &format!(
                    "must be 0 (off) or at least two ticks (t_safe = {} s): a source one tick late is not silent",
                    self.scheduling.t_safe
                ),
            );
        }
        ms("deadline.source_silence_ms", silence, 0, 10_000)?;
        let w = &self.watchdog;
        ms(
            "watchdog.heartbeat_period_ms",
            w.heartbeat_period_ms,
            1,
            10_000,
        )?;
        ms(
            "watchdog.heartbeat_timeout_ms",
            w.heartbeat_timeout_ms,
            1,
            60_000,
        )?;
        if w.heartbeat_timeout_ms <= w.heartbeat_period_ms {
            return bad(
                "watchdog.heartbeat_timeout_ms",
                w.heartbeat_timeout_ms,
                "must exceed watchdog.heartbeat_period_ms",
            );
        }
        ms(
            "watchdog.startup_timeout_ms",
            w.startup_timeout_ms,
            1,
            600_000,
        )?;
        ms(
            "watchdog.restart_backoff_ms",
            w.restart_backoff_ms,
            0,
            60_000,
        )?;
        ms(
            "watchdog.restart_backoff_max_ms",
            w.restart_backoff_max_ms,
            w.restart_backoff_ms,
            600_000,
        )?;
        ms(
            "watchdog.forgive_after_ms",
            w.forgive_after_ms,
            w.heartbeat_period_ms,
            600_000,
        )?;
        ms(
            "watchdog.retry_given_up_ms",
            w.retry_given_up_ms,
            0,
            3_600_000,
        )?;
        if w.forgive_after_outputs > 1_000_000 {
            return bad(
                "watchdog.forgive_after_outputs",
                w.forgive_after_outputs,
                "must be at most 1000000",
            );
        }
        if w.restart_limit > 1000 {
            return bad(
                "watchdog.restart_limit",
                w.restart_limit,
                "must be at most 1000",
            );
        }
        in_range(
            "fallback.comfort_decel",
            self.fallback.comfort_decel,
            0.5,
            5.0,
        )?;
        in_range(
            "fallback.emergency_decel",
            self.fallback.emergency_decel,
            self.fallback.comfort_decel,
            12.0,
        )?;
        non_negative("fallback.emergency_ttc", self.fallback.emergency_ttc)?;
        ms(
            "fallback.max_unconfirmed_ms",
            self.fallback.max_unconfirmed_ms,
            0,
            10_000,
        )?;
        if self.fallback.max_danger_replans == 0 || self.fallback.max_danger_replans > 100 {
            return bad(
                "fallback.max_danger_replans",
                self.fallback.max_danger_replans,
                "must be in 1..=100",
            );
        }
        in_range(
            "fallback.precheck_horizon",
            self.fallback.precheck_horizon,
            0.5,
            8.0,
        )?;
        in_range(
            "fallback.precheck_cv",
            self.fallback.precheck_cv,
            0.0,
            self.fallback.precheck_horizon,
        )?;
        in_range("fallback.watch_cv", self.fallback.watch_cv, 0.1, 8.0)?;
        in_range(
            "fallback.lost_radius",
            self.fallback.lost_radius,
            0.0,
            500.0,
        )?;
        ms(
            "fallback.lost_keep_ms",
            self.fallback.lost_keep_ms,
            0,
            10_000,
        )?;
        let l = &self.limits;
        positive("limits.max_speed", l.max_speed)?;
        positive("limits.max_accel", l.max_accel)?;
        positive("limits.max_decel", l.max_decel)?;
        positive("limits.max_lat_accel", l.max_lat_accel)?;
        positive("limits.max_curvature", l.max_curvature)?;
        positive("limits.max_jerk", l.max_jerk)?;
        positive("limits.start_tolerance", l.start_tolerance)?;
        // Pairs: a stop the validator would call infeasible, deadlines that outlast a tick.
        if self.fallback.emergency_decel > l.max_decel {
            return bad(
                "fallback.emergency_decel",
                self.fallback.emergency_decel,
                "must not exceed limits.max_decel",
            );
        }
        for (key, v) in [
            ("deadline.snapshot_ms", self.deadline.snapshot_ms),
            ("deadline.verdict_ms", self.deadline.verdict_ms),
            ("deadline.plan_ms", self.deadline.plan_ms),
        ] {
            // A worker silent for heartbeat_timeout is dead or hung: waiting longer for its
            // output only delays the fallback.
            if v >= w.heartbeat_timeout_ms {
                return bad(key, v, "must be shorter than watchdog.heartbeat_timeout_ms");
            }
        }
        for (key, v) in [
            ("deadline.verdict_ms", self.deadline.verdict_ms),
            ("deadline.plan_ms", self.deadline.plan_ms),
        ] {
            // Both are made from the tick's snapshot: a deadline before the snapshot's leaves
            // the worker no time, and the tick waits for the snapshot anyway.
            if v < self.deadline.snapshot_ms {
                return bad(key, v, "must not be shorter than deadline.snapshot_ms");
            }
        }
        if self.model.path.as_os_str().is_empty() {
            return bad("model.path", "\"\"", "must name the model directory");
        }
        if self.realtime.priority > 99 {
            return bad(
                "realtime.priority",
                self.realtime.priority,
                "must lie in [0, 99] (0: the normal scheduler)",
            );
        }
        Ok(())
    }

    /// `T_plan / T_safe`: how many safety ticks one planning cycle lasts.
    pub fn plan_ticks(&self) -> u32 {
        (self.scheduling.t_plan / self.scheduling.t_safe).round() as u32
    }

    /// How long a published trajectory may be followed with nothing newer, ns
    /// (`ActiveTrajectory::valid_until_ns − t0_ns`): one tick and a half — the next is due a
    /// tick later and may be late by up to half a tick.
    pub fn validity_ns(&self) -> i64 {
        (1.5 * self.scheduling.t_safe * 1e9).round() as i64
    }

    /// The config as TOML (what a run actually used, for reports).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_default()
    }
}

/// Whether `level` parses as a `tracing` filter directive list. Kept loose on purpose (the
/// binary parses it for real); this catches empty and obviously malformed values.
fn tracing_level_ok(level: &str) -> Result<(), ()> {
    let l = level.trim();
    if l.is_empty() {
        return Err(());
    }
    let ok = l.split(',').all(|d| {
        let lvl = d.rsplit('=').next().unwrap_or("");
        let lvl = lvl.trim();
        d.contains('=')
            && !lvl.is_empty()
            && ["trace", "debug", "info", "warn", "error", "off"].contains(&lvl)
            || ["trace", "debug", "info", "warn", "error", "off"].contains(&d.trim())
    });
    if ok { Ok(()) } else { Err(()) }
}

/// `value` as a TOML value when it parses as one (number, bool, quoted string, array), else as a
/// bare string, so `--set scheduling.mode=fixed` works without quotes.
fn parse_value(value: &str) -> toml::Value {
    match format!("v = {value}").parse::<toml::Table>() {
        Ok(mut t) => t
            .remove("v")
            .unwrap_or_else(|| toml::Value::String(value.into())),
        Err(_) => toml::Value::String(value.into()),
    }
}

fn set_key(table: &mut toml::Table, key: &str, value: toml::Value) -> Result<(), String> {
    let parts: Vec<&str> = key.split('.').collect();
    if parts.iter().any(|p| p.is_empty()) {
        return Err(format!("`{key}` is not a dotted key"));
    }
    let mut cur = table;
    for p in &parts[..parts.len() - 1] {
        let entry = cur
            .entry(p.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        cur = entry
            .as_table_mut()
            .ok_or_else(|| format!("`{p}` in `{key}` is not a table"))?;
    }
    cur.insert(parts[parts.len() - 1].to_string(), value);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn load(text: &str, overrides: &[&str]) -> Result<Config, ConfigError> {
        let o: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
        Config::from_toml_str(text, Path::new("test.toml"), &o)
    }

    #[test]
    fn defaults_are_valid() {
        let c = load("", &[]).unwrap();
        assert_eq!(c, Config::default());
        assert_eq!(c.plan_ticks(), 20);
    }

    #[test]
    fn shipped_default_toml_is_valid_and_complete() {
        let text = include_str!("../../config/default.toml");
        let c = load(text, &[]).unwrap();
        // Every key of the typed config is written out in the shipped file.
        let written: toml::Table = text.parse().unwrap();
        let full: toml::Table = toml::to_string(&c).unwrap().parse().unwrap();
        for (section, v) in &full {
            let keys = v.as_table().unwrap();
            let w = written
                .get(section)
                .and_then(|s| s.as_table())
                .unwrap_or_else(|| panic!("[{section}] missing"));
            for k in keys.keys() {
                assert!(w.contains_key(k), "config/default.toml lacks {section}.{k}");
            }
        }
    }

    #[test]
    fn unknown_key_is_named() {
        let e = load("[scheduling]\nt_plna = 2.0\n", &[]).unwrap_err();
        let m = e.to_string();
        assert!(m.contains("`scheduling.t_plna`"), "{m}");
        let e = load("[nonsense]\n", &[]).unwrap_err().to_string();
        assert!(e.contains("nonsense"), "{e}");
    }

    #[test]
    fn out_of_range_is_named() {
        let e = load("[scheduling]\nt_safe = 0.1\nt_plan = 0.25\n", &[])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("scheduling.t_plan") && e.contains("multiple"),
            "{e}"
        );
        let e = load("[planner]\nalpha = -1\n", &[])
            .unwrap_err()
            .to_string();
        assert!(e.contains("planner.alpha"), "{e}");
        let e = load("[scheduling]\nmode = \"sometimes\"\n", &[])
            .unwrap_err()
            .to_string();
        assert!(e.contains("scheduling.mode"), "{e}");
        let e = load("[deadline]\nplan_ms = \"soon\"\n", &[])
            .unwrap_err()
            .to_string();
        assert!(e.contains("deadline.plan_ms"), "{e}");
        // Silence shorter than two ticks would fire between two punctual scenes; 0 is off.
        let e = load("[deadline]\nsource_silence_ms = 150\n", &[])
            .unwrap_err()
            .to_string();
        assert!(e.contains("deadline.source_silence_ms"), "{e}");
        // A verdict due before the snapshot it judges.
        let e = load("[deadline]\nsnapshot_ms = 50\nverdict_ms = 40\n", &[])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("deadline.verdict_ms") && e.contains("deadline.snapshot_ms"),
            "{e}"
        );
        assert_eq!(
            load("[deadline]\nsnapshot_ms = 40\nverdict_ms = 40\n", &[])
                .unwrap()
                .deadline
                .verdict_ms,
            40
        );
        assert_eq!(
            load("[deadline]\nsource_silence_ms = 0\n", &[])
                .unwrap()
                .deadline
                .source_silence_ms,
            0
        );
        let e = load("[ipc]\nprefix = \"a/b\"\n", &[])
            .unwrap_err()
            .to_string();
        assert!(e.contains("ipc.prefix"), "{e}");
    }

    #[test]
    fn overrides_apply_and_are_checked() {
        let c = load(
            "",
            &[
                "scheduling.mode=fixed",
                "scheduling.t_plan=0.5",
                "planner.alpha=0",
                "monitor.prediction=mpp",
            ],
        )
        .unwrap();
        assert_eq!(c.scheduling.mode, SchedulingMode::Fixed);
        assert_eq!(c.plan_ticks(), 5);
        assert_eq!(c.planner.alpha, 0.0);
        assert_eq!(c.monitor.prediction, MonitorPrediction::Mpp);
        let c = load("", &["model.path=/tmp/m", "ipc.prefix=t1"]).unwrap();
        assert_eq!(c.model.path, PathBuf::from("/tmp/m"));
        assert_eq!(c.ipc.prefix, "t1");
        assert!(
            load("", &["scheduling.t_plan"])
                .unwrap_err()
                .to_string()
                .contains("key=value")
        );
        assert!(
            load("", &["scheduling.bogus=1"])
                .unwrap_err()
                .to_string()
                .contains("scheduling.bogus")
        );
        assert!(
            load("", &["scheduling.t_plan=0.33"])
                .unwrap_err()
                .to_string()
                .contains("scheduling.t_plan")
        );
    }

    #[test]
    fn syntax_error_names_file() {
        let e = load("[scheduling\n", &[]).unwrap_err().to_string();
        assert!(e.contains("test.toml"), "{e}");
    }
}

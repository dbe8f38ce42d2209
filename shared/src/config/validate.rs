//! One error per bad field, so a user fixes a config in one go.

use super::{Config, OnFull, TrafficKind};

/// Most UAVs an observation, a wire header and the per-UAV statistics are laid out for.
pub const MAX_UAVS: u32 = 16;
/// Most actors of one run: the per-actor arrays of the wire's statistics are this long.
pub const MAX_ACTORS: u32 = 16;

/// A field and what is wrong with it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field}: {problem}")]
pub struct FieldError {
    pub field: String,
    pub problem: Problem,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Problem {
    #[error("must be a finite number, got {0}")]
    NotFinite(f64),
    #[error("must be > 0, got {0}")]
    NotPositive(f64),
    #[error("must be ≥ 0, got {0}")]
    Negative(f64),
    #[error("must be in [{min}, {max}], got {value}")]
    OutOfRange { value: f64, min: f64, max: f64 },
    #[error("must be at least 1")]
    Zero,
    #[error("{0}")]
    Inconsistent(String),
}

struct Check {
    errors: Vec<FieldError>,
}

impl Check {
    fn push(&mut self, field: &str, problem: Problem) {
        self.errors.push(FieldError {
            field: field.to_string(),
            problem,
        });
    }
    fn finite(&mut self, field: &str, v: f64) -> bool {
        if v.is_finite() {
            true
        } else {
            self.push(field, Problem::NotFinite(v));
            false
        }
    }
    fn positive(&mut self, field: &str, v: f64) {
        if self.finite(field, v) && v <= 0.0 {
            self.push(field, Problem::NotPositive(v));
        }
    }
    fn non_negative(&mut self, field: &str, v: f64) {
        if self.finite(field, v) && v < 0.0 {
            self.push(field, Problem::Negative(v));
        }
    }
    fn range(&mut self, field: &str, v: f64, min: f64, max: f64) {
        if self.finite(field, v) && !(min..=max).contains(&v) {
            self.push(field, Problem::OutOfRange { value: v, min, max });
        }
    }
    fn any(&mut self, field: &str, v: f64) {
        self.finite(field, v);
    }
    fn at_least_one(&mut self, field: &str, v: u64) {
        if v == 0 {
            self.push(field, Problem::Zero);
        }
    }
    fn inconsistent(&mut self, field: &str, why: String) {
        self.push(field, Problem::Inconsistent(why));
    }
}

impl Config {
    /// Every violated constraint, in field order. Empty means valid.
    pub fn validate(&self) -> Vec<FieldError> {
        let mut c = Check { errors: Vec::new() };
        let e = &self.episode;
        c.positive("episode.dt_s", e.dt_s);
        c.at_least_one("episode.steps", e.steps.into());

        let l = &self.layout;
        c.positive("layout.isd_m", l.isd_m);
        if l.rings > 4 {
            c.push(
                "layout.rings",
                Problem::OutOfRange {
                    value: l.rings.into(),
                    min: 0.0,
                    max: 4.0,
                },
            );
        }
        if l.boresights_deg.is_empty() {
            c.inconsistent("layout.boresights_deg", "needs at least one sector".into());
        }
        for (i, b) in l.boresights_deg.iter().enumerate() {
            c.range(&format!("layout.boresights_deg[{i}]"), *b, -360.0, 360.0);
        }
        c.positive("layout.bs_height_m", l.bs_height_m);
        c.non_negative("layout.user_height_m", l.user_height_m);
        if l.user_height_m.is_finite()
            && l.bs_height_m.is_finite()
            && l.user_height_m >= l.bs_height_m
        {
            c.inconsistent(
                "layout.user_height_m",
                "must be below layout.bs_height_m".into(),
            );
        }

        let a = &self.antenna;
        c.any("antenna.peak_gain_dbi", a.peak_gain_dbi);
        c.positive("antenna.h3db_deg", a.h3db_deg);
        c.positive("antenna.v3db_deg", a.v3db_deg);
        c.range("antenna.tilt_deg", a.tilt_deg, -90.0, 90.0);
        c.non_negative("antenna.max_attenuation_db", a.max_attenuation_db);

        let u = &self.users;
        c.at_least_one("users.count", u.count.into());
        c.range("users.hotspot_fraction", u.hotspot_fraction, 0.0, 1.0);
        if u.hotspot_fraction > 0.0 {
            c.at_least_one("users.hotspots", u.hotspots.into());
        }
        c.positive("users.hotspot_sigma_m", u.hotspot_sigma_m);

        let t = &self.traffic;
        c.range("traffic.surge_probability", t.surge_probability, 0.0, 1.0);
        c.range("traffic.surge_factor_min", t.surge_factor_min, 1.0, 100.0);
        c.range("traffic.surge_factor_max", t.surge_factor_max, 1.0, 100.0);
        if t.surge_factor_max < t.surge_factor_min {
            c.inconsistent(
                "traffic.surge_factor_max",
                "must be ≥ traffic.surge_factor_min".into(),
            );
        }
        c.at_least_one("traffic.surge_steps_min", t.surge_steps_min.into());
        if t.surge_steps_max < t.surge_steps_min {
            c.inconsistent(
                "traffic.surge_steps_max",
                "must be ≥ traffic.surge_steps_min".into(),
            );
        }
        c.positive("traffic.demand_cap_mbps", t.demand_cap_mbps);
        if t.classes.is_empty() {
            c.inconsistent("traffic.classes", "needs at least one class".into());
        }
        let mut share_sum = 0.0;
        for (i, k) in t.classes.iter().enumerate() {
            let f = |name: &str| format!("traffic.classes[{i}].{name}");
            c.range(&f("share"), k.share, 0.0, 1.0);
            share_sum += k.share;
            c.positive(&f("mean_mbps"), k.mean_mbps);
            match k.kind {
                TrafficKind::LogNormal => match k.log_sigma {
                    Some(s) => c.range(&f("log_sigma"), s, 0.0, 5.0),
                    None => {
                        c.inconsistent(&f("log_sigma"), "required for kind = \"log_normal\"".into())
                    }
                },
                TrafficKind::OnOff => {
                    match k.on_mbps {
                        Some(on) => {
                            c.positive(&f("on_mbps"), on);
                            if on.is_finite() && k.mean_mbps.is_finite() && on <= k.mean_mbps {
                                c.inconsistent(&f("on_mbps"), "must exceed mean_mbps".into());
                            }
                        }
                        None => {
                            c.inconsistent(&f("on_mbps"), "required for kind = \"on_off\"".into())
                        }
                    }
                    if let Some(off) = k.off_mbps {
                        c.non_negative(&f("off_mbps"), off);
                        if off.is_finite() && k.mean_mbps.is_finite() && off >= k.mean_mbps {
                            c.inconsistent(&f("off_mbps"), "must be below mean_mbps".into());
                        }
                    }
                    match k.mean_on_steps {
                        Some(s) => c.range(&f("mean_on_steps"), s, 1.0, 1e6),
                        None => c.inconsistent(
                            &f("mean_on_steps"),
                            "required for kind = \"on_off\"".into(),
                        ),
                    }
                }
            }
        }
        if !t.classes.is_empty() && share_sum.is_finite() && (share_sum - 1.0).abs() > 1e-6 {
            c.inconsistent(
                "traffic.classes",
                format!("shares must sum to 1, they sum to {share_sum}"),
            );
        }

        let s = &self.cells;
        c.non_negative("cells.sleep_threshold_mbps", s.sleep_threshold_mbps);
        c.range("cells.outage_probability", s.outage_probability, 0.0, 1.0);
        c.range("cells.wake_demand_factor", s.wake_demand_factor, 0.0, 1e6);
        c.at_least_one("cells.wake_after_steps", s.wake_after_steps.into());

        let v = &self.uav;
        c.at_least_one("uav.count", v.count.into());
        if v.count > MAX_UAVS {
            c.inconsistent(
                "uav.count",
                format!(
                    "{} UAVs do not fit the observation and wire layout (at most {MAX_UAVS})",
                    v.count
                ),
            );
        }
        c.positive("uav.altitude_m", v.altitude_m);
        c.positive("uav.v_max_mps", v.v_max_mps);
        c.positive("uav.p_max_w", v.p_max_w);
        c.range("uav.sum_power_fraction", v.sum_power_fraction, 1e-9, 1.0);
        c.range("uav.start_power_fraction", v.start_power_fraction, 0.0, 1.0);
        c.non_negative("uav.alpha1", v.alpha1);
        c.non_negative("uav.alpha2", v.alpha2);

        let ch = &self.channel;
        c.positive("channel.carrier_hz", ch.carrier_hz);
        c.range("channel.pathloss_exponent", ch.pathloss_exponent, 1.0, 8.0);
        c.any("channel.los_a", ch.los_a);
        c.positive("channel.los_b", ch.los_b);
        c.non_negative("channel.eta_los_db", ch.eta_los_db);
        c.non_negative("channel.eta_nlos_db", ch.eta_nlos_db);
        c.any("channel.rician_k_db", ch.rician_k_db);
        c.any(
            "channel.gbs_pathloss_intercept_db",
            ch.gbs_pathloss_intercept_db,
        );
        c.positive("channel.gbs_pathloss_slope_db", ch.gbs_pathloss_slope_db);
        c.positive("channel.gbs_min_distance_m", ch.gbs_min_distance_m);
        c.non_negative("channel.shadowing_sigma_db", ch.shadowing_sigma_db);
        c.range("channel.gbs_power_dbm", ch.gbs_power_dbm, -50.0, 80.0);
        c.positive("channel.bandwidth_hz", ch.bandwidth_hz);
        c.range("channel.noise_psd_dbm_hz", ch.noise_psd_dbm_hz, -250.0, 0.0);
        c.non_negative("channel.noise_figure_db", ch.noise_figure_db);
        c.positive("channel.cell_capacity_mbps", ch.cell_capacity_mbps);

        let g = &self.gbs_power;
        c.at_least_one("gbs_power.n_trx", g.n_trx.into());
        c.non_negative("gbs_power.p0_w", g.p0_w);
        c.non_negative("gbs_power.delta_p", g.delta_p);
        c.non_negative("gbs_power.p_out_max_w", g.p_out_max_w);
        c.non_negative("gbs_power.p_sleep_w", g.p_sleep_w);

        let o = &self.observation;
        c.at_least_one("observation.nearest_users", o.nearest_users.into());
        c.positive("observation.radius_m", o.radius_m);
        c.positive("observation.demand_scale_mbps", o.demand_scale_mbps);

        c.non_negative("reward.w_coverage", self.reward.w_coverage);
        c.non_negative("reward.w_energy", self.reward.w_energy);

        let b = &self.baselines;
        c.at_least_one("baselines.knn_restarts", b.knn_restarts.into());
        c.range(
            "baselines.knn_power_fraction",
            b.knn_power_fraction,
            0.0,
            1.0,
        );
        c.at_least_one("baselines.greedy_headings", b.greedy_headings.into());
        if b.greedy_power_levels.is_empty() {
            c.inconsistent(
                "baselines.greedy_power_levels",
                "needs at least one level".into(),
            );
        }
        for (i, p) in b.greedy_power_levels.iter().enumerate() {
            c.range(&format!("baselines.greedy_power_levels[{i}]"), *p, 0.0, 1.0);
        }

        let m = &self.maddpg;
        c.range("maddpg.gamma", m.gamma, 0.0, 1.0);
        c.range("maddpg.tau", m.tau, 1e-9, 1.0);
        for (name, layers) in [
            ("maddpg.actor_hidden", &m.actor_hidden),
            ("maddpg.critic_hidden", &m.critic_hidden),
        ] {
            if layers.is_empty() {
                c.inconsistent(name, "needs at least one hidden layer".into());
            }
            for (i, w) in layers.iter().enumerate() {
                c.at_least_one(&format!("{name}[{i}]"), (*w).into());
            }
        }
        c.positive("maddpg.actor_lr", m.actor_lr);
        c.positive("maddpg.critic_lr", m.critic_lr);
        c.at_least_one("maddpg.batch_size", m.batch_size.into());
        c.positive("maddpg.actor_grad_clip", m.actor_grad_clip);
        c.positive("maddpg.critic_grad_clip", m.critic_grad_clip);
        c.at_least_one("maddpg.n_step", m.n_step.into());
        if m.n_step > self.episode.steps {
            c.inconsistent(
                "maddpg.n_step",
                format!(
                    "spans more steps than an episode has (episode.steps = {})",
                    self.episode.steps
                ),
            );
        }
        c.at_least_one("maddpg.updates_per_publish", m.updates_per_publish.into());
        c.range("maddpg.lr_decay_factor", m.lr_decay_factor, 0.0, 1.0);

        let n = &self.noise;
        c.non_negative("noise.theta", n.theta);
        c.any("noise.mu", n.mu);
        c.non_negative("noise.sigma", n.sigma);
        c.range("noise.sigma_decay", n.sigma_decay, 0.0, 1.0);
        c.non_negative("noise.sigma_min", n.sigma_min);

        let r = &self.replay;
        c.at_least_one("replay.capacity", r.capacity.into());
        c.range("replay.alpha", r.alpha, 0.0, 1.0);
        c.range("replay.beta_start", r.beta_start, 0.0, 1.0);
        c.range("replay.beta_end", r.beta_end, 0.0, 1.0);
        c.positive("replay.epsilon", r.epsilon);
        c.at_least_one("replay.beta_episodes", r.beta_episodes);

        let rl = &self.rate_limiter;
        c.at_least_one(
            "rate_limiter.min_size_to_sample",
            rl.min_size_to_sample.into(),
        );
        c.positive("rate_limiter.samples_per_insert", rl.samples_per_insert);
        c.non_negative("rate_limiter.error_buffer", rl.error_buffer);
        if rl.min_size_to_sample > r.capacity {
            c.inconsistent(
                "rate_limiter.min_size_to_sample",
                format!(
                    "{} exceeds replay.capacity = {}",
                    rl.min_size_to_sample, r.capacity
                ),
            );
        }
        if m.batch_size > rl.min_size_to_sample {
            c.inconsistent(
                "maddpg.batch_size",
                format!(
                    "{} exceeds rate_limiter.min_size_to_sample = {}",
                    m.batch_size, rl.min_size_to_sample
                ),
            );
        }

        // The limiter's no-deadlock condition (rate_limiter.rs): some insert or some sample is
        // always allowed; with `block` the learner takes whole batches of ipc.batch_rows rows.
        let (spi, eb) = (rl.samples_per_insert, rl.error_buffer);
        if spi.is_finite() && eb.is_finite() && spi > 0.0 && eb >= 0.0 {
            let batch = f64::from(m.batch_size);
            let rows = f64::from(self.ipc.batch_rows);
            if 2.0 * eb < spi + batch {
                c.inconsistent(
                    "rate_limiter.error_buffer",
                    format!(
                        "{eb} can deadlock: it must be at least (samples_per_insert + maddpg.batch_size) / 2 = {}",
                        (spi + batch) / 2.0
                    ),
                );
            } else if rl.on_full == OnFull::Block
                && (2.0 * eb < rows * spi + batch || eb < (rows - 1.0) * spi)
            {
                c.inconsistent(
                    "rate_limiter.error_buffer",
                    format!(
                        "{eb} can deadlock with on_full = \"block\" and whole batches of ipc.batch_rows = {rows}: it must be at least {}",
                        ((rows * spi + batch) / 2.0).max((rows - 1.0) * spi)
                    ),
                );
            }
        }
        if self.ipc.batch_rows > r.capacity {
            c.inconsistent(
                "ipc.batch_rows",
                format!(
                    "{} exceeds replay.capacity = {}",
                    self.ipc.batch_rows, r.capacity
                ),
            );
        }

        let tr = &self.train;
        c.at_least_one("train.episodes", tr.episodes);
        c.at_least_one("train.envs_per_actor", tr.envs_per_actor.into());
        c.at_least_one(
            "train.checkpoint_every_episodes",
            tr.checkpoint_every_episodes,
        );
        c.at_least_one("train.eval_episodes", tr.eval_episodes.into());
        c.at_least_one("train.max_nonfinite", tr.max_nonfinite);

        let i = &self.ipc;
        c.at_least_one("ipc.batch_rows", i.batch_rows.into());
        c.at_least_one("ipc.subscriber_buffer", i.subscriber_buffer.into());
        c.at_least_one("ipc.max_actors", i.max_actors.into());
        c.at_least_one("ipc.heartbeat_ms", i.heartbeat_ms);
        if i.peer_timeout_ms <= i.heartbeat_ms {
            c.inconsistent("ipc.peer_timeout_ms", "must exceed ipc.heartbeat_ms".into());
        }
        // A crash loop is bounded by this; thousands of restarts hide a broken setup.
        if i.max_respawns > 1000 {
            c.inconsistent(
                "ipc.max_respawns",
                format!("{} exceeds 1000", i.max_respawns),
            );
        }
        // The per-actor arrays of the wire's LearnerStats are this long.
        if i.max_actors > MAX_ACTORS {
            c.inconsistent(
                "ipc.max_actors",
                format!("{} exceeds {MAX_ACTORS}", i.max_actors),
            );
        }
        // One batch holds at least one step of every env of an actor.
        if i.batch_rows < tr.envs_per_actor {
            c.inconsistent(
                "ipc.batch_rows",
                format!(
                    "{} is below train.envs_per_actor = {}",
                    i.batch_rows, tr.envs_per_actor
                ),
            );
        }
        c.errors
    }
}

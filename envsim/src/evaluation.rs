//! Running policies on the same evaluation episodes (common random numbers) and summarising
//! them: coverage with its 95 % confidence interval, reward per step, UAV and system energy,
//! the saving against All-Cell-ON, and how often the QoS of covered users held
//! ([`QosContinuity`]).

use crate::action::Action;
use crate::baselines::Policy;
use crate::behaviour::{Behaviour, BehaviourTracker};
use crate::env::{Env, StepInfo};
use crate::episode_trace::{EpisodeTrace, TraceRecorder};
use crate::spec::EnvSpec;
use uavnes_shared::Config;
use uavnes_shared::config::CellMode;
pub use uavnes_shared::episode::EpisodeStats;
use uavnes_shared::streams::{Stream, seed_of};

/// Evaluation episodes use indices from here on, training episodes below: disjoint seeds.
pub const EVAL_EPISODE_BASE: u64 = 1 << 62;

/// The episode seed of evaluation episode `e` of a run.
pub fn eval_episode_seed(run_seed: u64, e: u64) -> u64 {
    seed_of(run_seed, Stream::Episode, EVAL_EPISODE_BASE + e)
}

/// The seed of a policy's own randomness in evaluation episode `e`.
pub fn eval_policy_seed(run_seed: u64, e: u64) -> u64 {
    seed_of(run_seed, Stream::Policy, EVAL_EPISODE_BASE + e)
}

/// Folds step infos into an episode's figures.
#[derive(Debug, Clone, Default)]
pub struct EpisodeAccumulator {
    coverage_sum: f64,
    reward_sum: f64,
    steps: u32,
    stats: EpisodeStats,
}

impl EpisodeAccumulator {
    pub fn add(&mut self, s: &StepInfo) {
        self.steps += 1;
        self.reward_sum += s.mean_reward;
        if s.sleeping_users > 0 {
            self.coverage_sum += s.coverage;
            self.stats.steps_with_sleeping_users += 1;
        }
        self.stats.uav_energy_j += s.uav_energy_j;
        self.stats.system_energy_j += s.gbs_energy_j + s.uav_energy_j;
        self.stats.all_on_energy_j += s.all_on_energy_j;
    }

    pub fn finish(&self) -> EpisodeStats {
        let mut s = self.stats;
        s.coverage = if s.steps_with_sleeping_users > 0 {
            self.coverage_sum / f64::from(s.steps_with_sleeping_users)
        } else {
            f64::NAN
        };
        s.reward_per_step = self.reward_sum / f64::from(self.steps.max(1));
        s
    }
}

/// Whether the QoS of covered users held over one episode.
///
/// A step t > 0 is *checked* when at least one user that was covered at step t − 1 (its best
/// UAV's rate met its demand) still needs UAV service at t (its home cell is still not
/// active). A checked step *held* when every such user is covered again at t: no user the
/// UAVs were serving lost its service. Users whose cell became active in between are served
/// by their cell and are not counted; a user covered again after a gap starts afresh.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub struct QosContinuity {
    pub held_steps: u32,
    pub checked_steps: u32,
}

impl QosContinuity {
    /// held / checked; NaN when no step was checked.
    pub fn fraction(&self) -> f64 {
        if self.checked_steps == 0 {
            f64::NAN
        } else {
            f64::from(self.held_steps) / f64::from(self.checked_steps)
        }
    }
}

/// Counts [`QosContinuity`] from the coverage of consecutive steps.
#[derive(Debug, Default)]
struct QosTracker {
    /// Sleeping-cell users of the current step, in the order of `env.coverage().covered`.
    users: Vec<u32>,
    was_covered: Vec<bool>,
    now_covered: Vec<bool>,
    counts: QosContinuity,
}

impl QosTracker {
    fn reset(&mut self, n_users: usize) {
        self.was_covered.clear();
        self.was_covered.resize(n_users, false);
        self.now_covered.clear();
        self.now_covered.resize(n_users, false);
        self.counts = QosContinuity::default();
    }

    fn before(&mut self, env: &Env) {
        self.users.clear();
        self.users.extend_from_slice(&env.links().users);
    }

    fn after(&mut self, env: &Env) {
        self.covered(&env.coverage().covered);
    }

    /// The coverage of the users taken in `before`, in their order.
    fn covered(&mut self, covered: &[bool]) {
        debug_assert_eq!(covered.len(), self.users.len());
        self.now_covered.iter_mut().for_each(|c| *c = false);
        let (mut checked, mut held) = (false, true);
        for (&u, &c) in self.users.iter().zip(covered) {
            let u = u as usize;
            if self.was_covered[u] {
                checked = true;
                held &= c;
            }
            self.now_covered[u] = c;
        }
        std::mem::swap(&mut self.was_covered, &mut self.now_covered);
        if checked {
            self.counts.checked_steps += 1;
            self.counts.held_steps += u32::from(held);
        }
    }
}

/// Runs one episode of `policy` on `env`; `per_step` receives every step's info.
pub fn run_episode(
    env: &mut Env,
    policy: &mut dyn Policy,
    episode_seed: u64,
    policy_seed: u64,
    per_step: impl FnMut(&StepInfo),
) -> EpisodeStats {
    struct PerStep<F>(F);
    impl<F: FnMut(&StepInfo)> StepHooks for PerStep<F> {
        fn before(&mut self, _: &Env) {}
        fn after(&mut self, _: &Env, info: &StepInfo) {
            (self.0)(info)
        }
    }
    run_observed(
        env,
        policy,
        episode_seed,
        policy_seed,
        &mut PerStep(per_step),
    )
}

/// What the episode loop calls just before each `env.step` (the step's sleeping users and
/// cell states are current) and just after it (its coverage is current).
trait StepHooks {
    fn before(&mut self, env: &Env);
    fn after(&mut self, env: &Env, info: &StepInfo);
}

fn run_observed(
    env: &mut Env,
    policy: &mut dyn Policy,
    episode_seed: u64,
    policy_seed: u64,
    hooks: &mut impl StepHooks,
) -> EpisodeStats {
    env.reset(episode_seed);
    policy.reset(env, policy_seed);
    let mut actions = vec![Action::default(); env.dims.n_uavs];
    let mut acc = EpisodeAccumulator::default();
    loop {
        policy.act(env, &mut actions);
        hooks.before(env);
        let info = env.step(&actions);
        acc.add(&info);
        hooks.after(env, &info);
        if info.done {
            return acc.finish();
        }
    }
}

/// Mean and 95 % confidence half-width (Student t) of a sample; NaNs are left out.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct MeanCi {
    pub mean: f64,
    pub ci95: f64,
    pub n: usize,
}

impl MeanCi {
    pub fn of(xs: &[f64]) -> MeanCi {
        let v: Vec<f64> = xs.iter().copied().filter(|x| !x.is_nan()).collect();
        let n = v.len();
        if n == 0 {
            return MeanCi {
                mean: f64::NAN,
                ci95: f64::NAN,
                n,
            };
        }
        let mean = v.iter().sum::<f64>() / n as f64;
        if n == 1 {
            return MeanCi {
                mean,
                ci95: f64::NAN,
                n,
            };
        }
        let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
        MeanCi {
            mean,
            ci95: t975(n - 1) * (var / n as f64).sqrt(),
            n,
        }
    }
}

/// The 0.975 quantile of Student's t with `df` degrees of freedom.
pub fn t975(df: usize) -> f64 {
    const T: [f64; 30] = [
        12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160,
        2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056,
        2.052, 2.048, 2.045, 2.042,
    ];
    match df {
        0 => f64::NAN,
        1..=30 => T[df - 1],
        // Cornish-Fisher expansion about the normal quantile.
        _ => {
            let z: f64 = 1.959_964;
            let d = df as f64;
            z + (z.powi(3) + z) / (4.0 * d)
                + (5.0 * z.powi(5) + 16.0 * z.powi(3) + 3.0 * z) / (96.0 * d * d)
        }
    }
}

/// One policy's evaluation.
#[derive(Debug, Clone, serde::Serialize)]
pub struct PolicyEvaluation {
    pub policy: String,
    pub episodes: Vec<EpisodeStats>,
    /// QoS continuity of each episode, parallel to `episodes`.
    pub qos: Vec<QosContinuity>,
    /// How the UAVs flew in each episode, parallel to `episodes` (empty when read from an
    /// `eval.json` written before it was recorded).
    pub behaviour: Vec<Behaviour>,
    /// Mean over episodes of the fleet's mean reward at each step t (the paper's Fig. 4).
    pub reward_by_step: Vec<f64>,
    /// Mean over episodes of C(t) at each step t (steps without sleeping users left out).
    pub coverage_by_step: Vec<f64>,
    /// The recorded episode, when one was asked for (kept out of the JSON of the table).
    #[serde(skip)]
    pub trace: Option<EpisodeTrace>,
}

/// The summary line of a policy.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Summary {
    pub policy: String,
    pub episodes: usize,
    pub coverage: MeanCi,
    pub reward_per_step: MeanCi,
    pub uav_energy_j: MeanCi,
    pub system_energy_j: MeanCi,
    /// 1 − Σ E_system / Σ E_All-Cell-ON over the episodes.
    pub energy_saving: f64,
    /// Σ held / Σ checked steps over the episodes ([`QosContinuity`]); NaN when none was
    /// checked (All-Cell-ON, whose cells serve everybody).
    pub qos_held: f64,
    /// Over every UAV-step of the episodes ([`Behaviour`]).
    pub hover_fraction: f64,
    pub mean_speed_mps: f64,
    /// Over every step of the episodes.
    pub shared_cell_fraction: f64,
}

impl PolicyEvaluation {
    pub fn summary(&self) -> Summary {
        let col = |f: fn(&EpisodeStats) -> f64| self.episodes.iter().map(f).collect::<Vec<_>>();
        let system: f64 = self.episodes.iter().map(|e| e.system_energy_j).sum();
        let all_on: f64 = self.episodes.iter().map(|e| e.all_on_energy_j).sum();
        let behaviour = Behaviour::total(&self.behaviour);
        Summary {
            policy: self.policy.clone(),
            episodes: self.episodes.len(),
            coverage: MeanCi::of(&col(|e| e.coverage)),
            reward_per_step: MeanCi::of(&col(|e| e.reward_per_step)),
            uav_energy_j: MeanCi::of(&col(|e| e.uav_energy_j)),
            system_energy_j: MeanCi::of(&col(|e| e.system_energy_j)),
            energy_saving: 1.0 - system / all_on,
            qos_held: QosContinuity {
                held_steps: self.qos.iter().map(|q| q.held_steps).sum(),
                checked_steps: self.qos.iter().map(|q| q.checked_steps).sum(),
            }
            .fraction(),
            hover_fraction: behaviour.hover_fraction(),
            mean_speed_mps: behaviour.mean_speed_mps(),
            shared_cell_fraction: behaviour.shared_cell_fraction(),
        }
    }
}

/// Evaluates `policy` on episodes `0..episodes` of the run seed. A policy that wants every
/// cell on gets an environment in All-Cell-ON mode (same users and traffic).
pub fn evaluate(
    config: &Config,
    policy: &mut dyn Policy,
    episodes: u32,
    run_seed: u64,
    on_episode: impl FnMut(u32),
) -> PolicyEvaluation {
    let spec = EnvSpec::paper(config);
    evaluate_traced(config, &spec, policy, episodes, run_seed, None, on_episode)
}

/// The evaluation's hooks: per-step sums, QoS continuity, behaviour, and the trace of one
/// episode.
struct EvalHooks {
    t: usize,
    reward_sum: Vec<f64>,
    coverage_sum: Vec<(f64, u32)>,
    qos: QosTracker,
    behaviour: BehaviourTracker,
    recorder: Option<TraceRecorder>,
}

impl StepHooks for EvalHooks {
    fn before(&mut self, env: &Env) {
        self.qos.before(env);
        self.behaviour.before(env);
        if let Some(r) = &mut self.recorder {
            r.before(env);
        }
    }

    fn after(&mut self, env: &Env, s: &StepInfo) {
        self.reward_sum[self.t] += s.mean_reward;
        if s.sleeping_users > 0 {
            self.coverage_sum[self.t].0 += s.coverage;
            self.coverage_sum[self.t].1 += 1;
        }
        self.t += 1;
        self.qos.after(env);
        self.behaviour.after(env);
        if let Some(r) = &mut self.recorder {
            r.after(env);
        }
    }
}

/// [`evaluate`] in the environment of `spec` (the one a trained policy observes), also
/// recording evaluation episode `trace_episode` step by step for the map (only that one: the
/// others run without the copies).
pub fn evaluate_traced(
    config: &Config,
    spec: &EnvSpec,
    policy: &mut dyn Policy,
    episodes: u32,
    run_seed: u64,
    trace_episode: Option<u32>,
    mut on_episode: impl FnMut(u32),
) -> PolicyEvaluation {
    let mut c = config.clone();
    if policy.all_cells_on() {
        c.cells.mode = CellMode::AllOn;
    }
    let mut env = Env::with_spec(&c, spec);
    let steps = env.steps() as usize;
    let mut hooks = EvalHooks {
        t: 0,
        reward_sum: vec![0.0; steps],
        coverage_sum: vec![(0.0, 0u32); steps],
        qos: QosTracker::default(),
        behaviour: BehaviourTracker::default(),
        recorder: None,
    };
    let mut out = Vec::with_capacity(episodes as usize);
    let mut qos = Vec::with_capacity(episodes as usize);
    let mut behaviour = Vec::with_capacity(episodes as usize);
    let mut trace = None;
    let name = policy.name().to_string();
    for e in 0..episodes {
        let episode_seed = eval_episode_seed(run_seed, u64::from(e));
        let policy_seed = eval_policy_seed(run_seed, u64::from(e));
        hooks.t = 0;
        hooks.qos.reset(env.dims.n_users);
        hooks.behaviour.reset();
        if trace_episode == Some(e) {
            // The recorder needs the reset episode: reset here, and again in the loop (a
            // reset is a pure function of the seed).
            env.reset(episode_seed);
            hooks.recorder = Some(TraceRecorder::start(
                &env,
                &name,
                e,
                episode_seed,
                c.layout.isd_m,
            ));
        }
        let stats = run_observed(&mut env, policy, episode_seed, policy_seed, &mut hooks);
        out.push(stats);
        qos.push(hooks.qos.counts);
        behaviour.push(hooks.behaviour.counts);
        if let Some(r) = hooks.recorder.take() {
            trace = Some(r.finish());
        }
        on_episode(e);
    }
    let n = f64::from(episodes.max(1));
    PolicyEvaluation {
        policy: name,
        episodes: out,
        qos,
        behaviour,
        reward_by_step: hooks.reward_sum.iter().map(|r| r / n).collect(),
        coverage_by_step: hooks
            .coverage_sum
            .iter()
            .map(|(s, k)| if *k > 0 { s / f64::from(*k) } else { f64::NAN })
            .collect(),
        trace,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Steps of (sleeping-cell users, which of them are covered).
    fn continuity(steps: &[(&[u32], &[bool])]) -> QosContinuity {
        let mut q = QosTracker::default();
        q.reset(4);
        for (users, covered) in steps {
            q.users = users.to_vec();
            q.covered(covered);
        }
        q.counts
    }

    #[test]
    fn qos_holds_while_no_covered_user_loses_service() {
        let q = continuity(&[
            // Nobody was covered before: not checked.
            (&[0, 1, 2], &[true, false, true]),
            // User 2 was covered and is not: checked, broken.
            (&[0, 1, 2], &[true, true, false]),
            // User 2's cell is back (it left the set); 0 and 1 still covered: held.
            (&[0, 1], &[true, true]),
            // User 2 sleeps again, uncovered: it starts afresh, so this step held.
            (&[0, 1, 2], &[true, true, false]),
            // Every previously covered user left: not checked.
            (&[3], &[false]),
        ]);
        assert_eq!(
            q,
            QosContinuity {
                held_steps: 2,
                checked_steps: 3
            }
        );
        assert!((q.fraction() - 2.0 / 3.0).abs() < 1e-12);
        assert!(QosContinuity::default().fraction().is_nan());
    }
}

//! Target choice with temporal abstraction, learned by independent SMDP double DQN
//! (`lab.algo = "option_dqn"`; docs/experiments.md §9).
//!
//! Each UAV chooses, from its own o_i (the paper's, eq. 24), one of K + 2 targets: the centre of
//! one of the K cells (constants of the layout, so the choice adds nothing to what o_i carries),
//! the centroid of the sleeping-cell users o_i shows, or where it is (stay). A fixed controller
//! flies there at up to v_max at a fixed power and stops. A flight lasts until the UAV arrives
//! or `max_option_steps` pass, a stay `stay_steps`; so a transit is one decision, and its credit
//! does not have to cross 20–40 steps of bootstraps. The option's return is its discounted
//! eq.-27 reward R = Σ_{j<τ} γ^j r_i(t + j), its target y = R + γ^τ Q'(o', argmax_a Q(o', a))
//! (double DQN), with a Huber loss. The UAVs are alike and share one Q-network; each learns from
//! its own reward, as the paper's agents do. With `mask_active_cells`, an active cell's centre
//! (o_i's cell states say which) is not a choice, in acting and in the argmax of the target.
//!
//! Read top to bottom: the targets, the controller, the policy (what evaluation runs, and what
//! [`crate::option_vdn`] and [`crate::option_mappo`] act with too), the replay, the update, the
//! `Credit` seam (how decisions become rows; [`crate::option_vdn`] has the fleet's), the
//! training loop.

use crate::config::{LabConfig, OptionDqnConfig};
use rand::{Rng, SeedableRng};
use std::io;
use std::ops::Range;
use std::path::Path;
use std::time::Instant;
use uavnes_actor::rollout::train_episode_seed;
use uavnes_envsim::evaluation::EpisodeAccumulator;
use uavnes_envsim::layout::{Layout, Xy};
use uavnes_envsim::observation::CellStates;
use uavnes_envsim::{Action, Env, EnvSpec, Policy};
use uavnes_learner::maddpg::UpdateStats;
use uavnes_learner::optim::{Adam, clip_grad_norm};
use uavnes_learner::train::metrics::{MetricsWriter, Totals};
use uavnes_shared::Config;
use uavnes_shared::nn::{Cache, Head, Mlp, MlpShape, Scratch, polyak};
use uavnes_shared::streams::{Stream, StreamRng, rng};

/// The name the evaluation table gives the trained policy.
pub const NAME: &str = "option_dqn";

// -------------------------------------------------------------------------------------------
// Targets and controller

/// What a UAV can choose: K cell centres, then the observed users' centroid, then stay.
#[derive(Debug, Clone)]
pub struct Targets {
    centres_xy_m: Vec<Xy>,
    nearest_users: usize,
    radius_m: f64,
}

impl Targets {
    pub fn new(c: &Config) -> Targets {
        let layout = Layout::new(&c.layout);
        Targets {
            centres_xy_m: (0..layout.n_cells())
                .map(|k| cell_centre_xy_m(&layout, c.layout.isd_m, k))
                .collect(),
            nearest_users: c.observation.nearest_users as usize,
            radius_m: c.observation.radius_m,
        }
    }

    pub fn len(&self) -> usize {
        self.centres_xy_m.len() + 2
    }

    pub fn is_empty(&self) -> bool {
        false
    }

    fn centroid(&self) -> usize {
        self.centres_xy_m.len()
    }

    fn stay(&self) -> usize {
        self.centres_xy_m.len() + 1
    }

    /// Whether choice `a` is open to a UAV whose o_i is `o_i`: with `mask` (the range of o_i's
    /// cell states), an active cell's centre is not (its users need no UAV); the centroid and
    /// stay always are.
    pub fn available(&self, mask: &Option<Range<usize>>, o_i: &[f32], a: usize) -> bool {
        match mask {
            Some(r) if a < self.centres_xy_m.len() => !CellStates::active(&o_i[r.clone()], a),
            _ => true,
        }
    }

    /// Where choice `a` sends UAV `i` of `env` now.
    pub fn target_xy_m(&self, env: &Env, i: usize, a: usize) -> Xy {
        let q = env.uav_xy_m()[i];
        if a < self.centres_xy_m.len() {
            return self.centres_xy_m[a];
        }
        if a == self.centroid() {
            let view = env.view();
            let (near, n) = view.nearest_users(q, self.nearest_users, self.radius_m);
            if n > 0 {
                let mut sum = [0.0, 0.0];
                for &(_, j) in &near[..n] {
                    sum[0] += env.users_xy_m()[j][0];
                    sum[1] += env.users_xy_m()[j][1];
                }
                return [sum[0] / n as f64, sum[1] / n as f64];
            }
        }
        q
    }
}

/// A sector's centre: its site moved a third of the inter-site distance along the boresight.
pub fn cell_centre_xy_m(layout: &Layout, isd_m: f64, cell: usize) -> Xy {
    let c = &layout.cells[cell];
    let site = layout.sites_xy_m[c.site];
    let b = c.boresight_deg.to_radians();
    layout.area.clamp([
        site[0] + isd_m / 3.0 * b.cos(),
        site[1] + isd_m / 3.0 * b.sin(),
    ])
}

/// One UAV's decision under way.
#[derive(Debug, Clone, Copy)]
struct Flight {
    choice: usize,
    target_xy_m: Xy,
    steps: u32,
    /// Steps after which the decision ends even short of its target.
    limit: u32,
    /// Whether arriving ends it.
    on_arrival: bool,
}

/// How the controller flies UAV `i` to its target: straight, at up to v_max, at a fixed power.
fn controller(env: &Env, i: usize, f: &Flight, power_w: f64) -> Action {
    let q = env.uav_xy_m()[i];
    let dt = env.dt_s();
    let t = f.target_xy_m;
    Action {
        v_mps: env
            .limits
            .clip_velocity([(t[0] - q[0]) / dt, (t[1] - q[1]) / dt]),
        power_w,
    }
}

/// Whether a decision ends after its latest step: the UAV is at its target (a flight that
/// ends on arrival), or the decision's steps are up.
fn ended(env: &Env, i: usize, f: &Flight) -> bool {
    let q = env.uav_xy_m()[i];
    let arrived = f.on_arrival && (q[0] - f.target_xy_m[0]).hypot(q[1] - f.target_xy_m[1]) < 1e-6;
    arrived || f.steps >= f.limit
}

// -------------------------------------------------------------------------------------------
// The policy

/// The trained choice and its controller, as evaluation and training run it.
pub struct OptionPolicy {
    pub q: Mlp,
    targets: Targets,
    power_w: f64,
    max_option_steps: u32,
    stay_steps: u32,
    /// Every decision lasts this many steps, arrived or not (all UAVs decide together);
    /// `None`: a flight ends on arrival, a stay after `stay_steps`.
    pub fixed_steps: Option<u32>,
    /// How decisions are drawn from the network's scores (greedy in evaluation).
    pub draw: Draw,
    name: &'static str,
    /// The cell states' range in o_i when active cells are masked (`mask_active_cells`).
    mask: Option<Range<usize>>,
    masked: bool,
    rng: StreamRng,
    flights: Vec<Option<Flight>>,
    obs: Vec<f32>,
    q_values: Vec<f32>,
    scratch: Scratch,
}

impl OptionPolicy {
    pub fn new(c: &Config, o: &OptionDqnConfig, q: Mlp) -> OptionPolicy {
        let targets = Targets::new(c);
        let scratch = Scratch::new(q.shape());
        OptionPolicy {
            q_values: vec![0.0; targets.len()],
            targets,
            power_w: o.power_fraction * c.uav.p_max_w,
            max_option_steps: o.max_option_steps,
            stay_steps: o.stay_steps,
            fixed_steps: None,
            draw: Draw::Greedy,
            name: NAME,
            mask: None,
            masked: o.mask_active_cells,
            rng: StreamRng::seed_from_u64(0),
            flights: Vec::new(),
            obs: Vec::new(),
            scratch,
            q,
        }
    }

    /// A new decision for UAV `i`, whose o_i is `self.obs`, drawn by `self.draw` among the open
    /// choices.
    fn choose(&mut self) -> usize {
        let open = |a: usize| self.targets.available(&self.mask, &self.obs, a);
        if let Draw::EpsilonGreedy(eps) = self.draw
            && eps > 0.0
            && self.rng.random::<f64>() < eps
        {
            let n_open = (0..self.targets.len()).filter(|&a| open(a)).count();
            let k = self.rng.random_range(0..n_open);
            return (0..self.targets.len())
                .filter(|&a| open(a))
                .nth(k)
                .expect("k < n_open");
        }
        self.q
            .forward_one(&self.obs, &mut self.scratch, &mut self.q_values);
        if let Draw::Softmax = self.draw {
            let u = self.rng.random::<f64>();
            return sample_softmax(&self.q_values, open, u);
        }
        argmax_where(&self.q_values, open)
    }

    /// Starts decision `choice` for UAV `i`.
    fn start(&mut self, env: &Env, i: usize, choice: usize) {
        let limit = match self.fixed_steps {
            Some(k) => k,
            None if choice == self.targets.stay() => self.stay_steps,
            None => self.max_option_steps,
        };
        self.flights[i] = Some(Flight {
            choice,
            target_xy_m: self.targets.target_xy_m(env, i, choice),
            steps: 0,
            limit,
            on_arrival: self.fixed_steps.is_none() && choice != self.targets.stay(),
        });
    }

    /// The fleet's actions; for each UAV whose decision ended (or that has none yet) a new one
    /// is taken from its o_i, after `decided(i, previous choice, o_i)` is told.
    pub fn act_with(
        &mut self,
        env: &Env,
        actions: &mut [Action],
        mut decided: impl FnMut(usize, Option<usize>, &[f32]),
    ) {
        for i in 0..actions.len() {
            let previous = self.flights[i];
            if previous.is_none_or(|f| ended(env, i, &f)) {
                env.observation(i, &mut self.obs);
                decided(i, previous.map(|f| f.choice), &self.obs);
                let choice = self.choose();
                self.start(env, i, choice);
            }
            let f = self.flights[i].as_mut().expect("just started");
            actions[i] = controller(env, i, f, self.power_w);
            f.steps += 1;
        }
    }

    /// The policy under the name the evaluation table gives it.
    pub fn named(mut self, name: &'static str) -> OptionPolicy {
        self.name = name;
        self
    }

    /// The choice of UAV `i`'s decision under way.
    pub fn choice(&self, i: usize) -> Option<usize> {
        self.flights.get(i).copied().flatten().map(|f| f.choice)
    }
}

/// How a policy draws a decision from its network's scores over the open choices.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Draw {
    /// The highest score (evaluation).
    Greedy,
    /// A uniform open choice with probability ε, else the highest score (DQN's exploration).
    EpsilonGreedy(f64),
    /// From softmax(scores) over the open choices (an on-policy learner's, the scores logits).
    Softmax,
}

/// softmax(v) over the indices `open` allows, by log-sum-exp; closed ones get probability 0.
pub fn softmax_where(v: &[f32], open: impl Fn(usize) -> bool, out: &mut [f32]) {
    let max = (0..v.len())
        .filter(|&a| open(a))
        .map(|a| v[a])
        .fold(f32::NEG_INFINITY, f32::max);
    let mut sum = 0.0;
    for (a, p) in out.iter_mut().enumerate() {
        *p = if open(a) { (v[a] - max).exp() } else { 0.0 };
        sum += *p;
    }
    out.iter_mut().for_each(|p| *p /= sum);
}

/// The open index whose cumulative softmax probability first exceeds `u` ∈ [0, 1).
fn sample_softmax(v: &[f32], open: impl Fn(usize) -> bool, u: f64) -> usize {
    let max = (0..v.len())
        .filter(|&a| open(a))
        .map(|a| v[a])
        .fold(f32::NEG_INFINITY, f32::max);
    let w = |a: usize| {
        if open(a) {
            f64::from(v[a] - max).exp()
        } else {
            0.0
        }
    };
    let total: f64 = (0..v.len()).map(w).sum();
    let mut acc = 0.0;
    let mut last = 0;
    for a in (0..v.len()).filter(|&a| open(a)) {
        acc += w(a) / total;
        last = a;
        if u < acc {
            return a;
        }
    }
    last
}

/// The first index of the largest value among those `open` allows (at least one must be).
fn argmax_where(v: &[f32], open: impl Fn(usize) -> bool) -> usize {
    let mut best = None;
    for (k, &x) in v.iter().enumerate() {
        if open(k) && best.is_none_or(|b: usize| x > v[b]) {
            best = Some(k);
        }
    }
    best.expect("an open choice")
}

impl Policy for OptionPolicy {
    fn name(&self) -> &str {
        self.name
    }

    fn reset(&mut self, env: &Env, seed: u64) {
        self.rng = StreamRng::seed_from_u64(seed);
        self.flights.clear();
        self.flights.resize(env.dims.n_uavs, None);
        self.mask = self.masked.then(|| {
            env.spec()
                .obs
                .range(CellStates::NAME)
                .expect("o_i has the cell states")
        });
        self.obs.resize(env.dims.obs, 0.0);
    }

    fn act(&mut self, env: &Env, actions: &mut [Action]) {
        self.act_with(env, actions, |_, _, _| {});
    }
}

// -------------------------------------------------------------------------------------------
// Replay and update

/// A decision under way, as its replay row will hold it: o_i at its start, and its discounted
/// return R = Σ_{j<τ} γ^j r(t + j) and γ^τ after the τ steps so far.
#[derive(Debug, Clone, PartialEq)]
pub struct OptionReturn {
    pub start_obs: Vec<f32>,
    pub ret: f64,
    pub discount: f64,
}

impl OptionReturn {
    pub fn new(obs_dim: usize) -> OptionReturn {
        OptionReturn {
            start_obs: vec![0.0; obs_dim],
            ret: 0.0,
            discount: 1.0,
        }
    }

    /// A new decision from `o_i`.
    pub fn start(&mut self, o_i: &[f32]) {
        self.start_obs.copy_from_slice(o_i);
        self.ret = 0.0;
        self.discount = 1.0;
    }

    /// One step's reward `r` under discount `gamma`.
    pub fn add(&mut self, r: f64, gamma: f64) {
        self.ret += self.discount * r;
        self.discount *= gamma;
    }
}

/// Decisions, uniformly sampled. A row holds `agents` decisions taken together and one return:
/// (o at the start, choice) per agent, R, γ^τ, o at the end per agent. Independent learners
/// store one agent per row; value decomposition (`option_vdn`) the whole fleet.
pub(crate) struct Replay {
    obs_dim: usize,
    agents: usize,
    capacity: usize,
    len: usize,
    next: usize,
    obs: Vec<f32>,
    next_obs: Vec<f32>,
    choice: Vec<usize>,
    ret: Vec<f32>,
    discount: Vec<f32>,
}

impl Replay {
    pub(crate) fn new(capacity: usize, agents: usize, obs_dim: usize) -> Replay {
        Replay {
            obs_dim,
            agents,
            capacity,
            len: 0,
            next: 0,
            obs: vec![0.0; capacity * agents * obs_dim],
            next_obs: vec![0.0; capacity * agents * obs_dim],
            choice: vec![0; capacity * agents],
            ret: vec![0.0; capacity],
            discount: vec![0.0; capacity],
        }
    }

    pub(crate) fn len(&self) -> usize {
        self.len
    }

    /// One row: each agent's decision (o at its start), its choice and o at its end, with the
    /// row's return and γ^τ.
    pub(crate) fn push(
        &mut self,
        start_obs: &[f32],
        choices: &[usize],
        ret: f64,
        discount: f64,
        next_obs: &[f32],
    ) {
        let (k, w) = (self.next, self.agents * self.obs_dim);
        self.obs[k * w..(k + 1) * w].copy_from_slice(start_obs);
        self.next_obs[k * w..(k + 1) * w].copy_from_slice(next_obs);
        self.choice[k * self.agents..(k + 1) * self.agents].copy_from_slice(choices);
        self.ret[k] = ret as f32;
        self.discount[k] = discount as f32;
        self.next = (k + 1) % self.capacity;
        self.len = (self.len + 1).min(self.capacity);
    }
}

/// The learner: the online and target Q-networks (one, shared by the UAVs), Adam, and the
/// buffers of one update.
pub(crate) struct Learner {
    pub(crate) online: Mlp,
    target: Mlp,
    adam: Adam,
    grad_clip: f32,
    tau: f32,
    batch: usize,
    x: Vec<f32>,
    x_next: Vec<f32>,
    picked: Vec<usize>,
    y: Vec<f32>,
    d_out: Vec<f32>,
    grad: Vec<f32>,
    cache: Cache,
    targets: Targets,
    mask: Option<Range<usize>>,
}

impl Learner {
    pub(crate) fn new(
        q: Mlp,
        o: &OptionDqnConfig,
        targets: Targets,
        mask: Option<Range<usize>>,
    ) -> Learner {
        let n = q.n_params();
        Learner {
            targets,
            mask,
            target: q.clone(),
            adam: Adam::new(n, o.lr as f32),
            grad_clip: o.grad_clip as f32,
            tau: o.tau as f32,
            batch: o.batch_size,
            x: Vec::new(),
            x_next: Vec::new(),
            picked: Vec::new(),
            y: Vec::new(),
            d_out: Vec::new(),
            grad: vec![0.0; n],
            cache: Cache::new(),
            online: q,
        }
    }

    /// One double-DQN step on a uniform batch of rows; returns the mean Huber loss. A row's
    /// value is the sum of its agents' Q (one agent: plain DQN; the fleet: VDN, Sunehag et al.
    /// 2018): Q_tot = Σ_i Q(o_i, a_i), y = R + γ^τ Σ_i Q'(o'_i, argmax_a Q(o'_i, a)).
    pub(crate) fn update(&mut self, replay: &Replay, rng: &mut StreamRng) -> f32 {
        let (b, n) = (self.batch, replay.agents);
        let w = n * replay.obs_dim;
        let n_a = self.online.n_out();
        self.x.clear();
        self.x_next.clear();
        let rows: Vec<usize> = (0..b).map(|_| rng.random_range(0..replay.len)).collect();
        for &k in &rows {
            self.x.extend_from_slice(&replay.obs[k * w..(k + 1) * w]);
            self.x_next
                .extend_from_slice(&replay.next_obs[k * w..(k + 1) * w]);
        }
        // a* = argmax_a Q(o', a) by the online net, valued by the target net.
        let online_next = self.online.forward(&self.x_next, b * n, &mut self.cache);
        self.picked.clear();
        let (targets, mask) = (&self.targets, &self.mask);
        self.picked.extend(
            online_next
                .chunks_exact(n_a)
                .zip(self.x_next.chunks_exact(replay.obs_dim))
                .map(|(q, o)| argmax_where(q, |a| targets.available(mask, o, a))),
        );
        let target_next = self.target.forward(&self.x_next, b * n, &mut self.cache);
        self.y.clear();
        for (r, &k) in rows.iter().enumerate() {
            let next: f32 = (r * n..(r + 1) * n)
                .map(|j| target_next[j * n_a + self.picked[j]])
                .sum();
            self.y.push(replay.ret[k] + replay.discount[k] * next);
        }
        let q = self.online.forward(&self.x, b * n, &mut self.cache);
        self.d_out.clear();
        self.d_out.resize(b * n * n_a, 0.0);
        let mut loss = 0.0;
        for (r, &k) in rows.iter().enumerate() {
            let chosen = |j: usize| j * n_a + replay.choice[k * n + j - r * n];
            let total: f32 = (r * n..(r + 1) * n).map(|j| q[chosen(j)]).sum();
            let delta = total - self.y[r];
            // Huber with threshold 1: quadratic near 0, linear beyond.
            loss += if delta.abs() <= 1.0 {
                0.5 * delta * delta
            } else {
                delta.abs() - 0.5
            };
            for j in r * n..(r + 1) * n {
                self.d_out[chosen(j)] = delta.clamp(-1.0, 1.0) / b as f32;
            }
        }
        self.grad.iter_mut().for_each(|g| *g = 0.0);
        self.online
            .backward(&mut self.cache, &self.d_out, &mut self.grad, None);
        clip_grad_norm(&mut self.grad, self.grad_clip);
        self.adam.step(self.online.params_mut(), &self.grad);
        polyak(self.target.params_mut(), self.online.params(), self.tau);
        loss / b as f32
    }
}

// -------------------------------------------------------------------------------------------
// Training

/// What a training ended with.
pub struct Trained {
    pub policy: OptionPolicy,
    pub episodes: u64,
    pub updates: u64,
    pub wall_s: f64,
}

/// ε after `episode` of `episodes`: linear from `eps_start` to `eps_end` over `eps_fraction`.
fn epsilon_at(o: &OptionDqnConfig, episode: u64, episodes: u64) -> f64 {
    let span = (o.eps_fraction * episodes as f64).max(1.0);
    let f = (episode as f64 / span).min(1.0);
    o.eps_start + f * (o.eps_end - o.eps_start)
}

/// How decisions and rewards become replay rows: the credit assignment of a learner over
/// [`OptionPolicy`]'s choices.
pub(crate) trait Credit {
    /// Decisions per replay row.
    fn agents(&self) -> usize;
    /// Every decision lasts this many steps ([`OptionPolicy::fixed_steps`]).
    fn fixed_steps(&self) -> Option<u32>;
    /// UAV `i` of env `e` takes a new decision from `o_i`, ending `previous` (if any) there;
    /// returns the rows written.
    fn decided(
        &mut self,
        e: usize,
        i: usize,
        previous: Option<usize>,
        o_i: &[f32],
        replay: &mut Replay,
    ) -> u64;
    /// The rewards r_i (eq. 27) of env `e`'s latest step.
    fn rewarded(&mut self, e: usize, rewards: &[f64]);
    /// Env `e`'s episode hit its time limit: the decisions under way end with o(T), which they
    /// bootstrap from; returns the rows written.
    fn truncated(&mut self, e: usize, env: &Env, policy: &OptionPolicy, replay: &mut Replay)
    -> u64;
}

/// Independent learners: each UAV's decision is a row of its own, with its own return.
struct Independent {
    n_uavs: usize,
    gamma: f64,
    pending: Vec<OptionReturn>,
    obs: Vec<f32>,
}

impl Credit for Independent {
    fn agents(&self) -> usize {
        1
    }

    fn fixed_steps(&self) -> Option<u32> {
        None
    }

    fn decided(
        &mut self,
        e: usize,
        i: usize,
        previous: Option<usize>,
        o_i: &[f32],
        replay: &mut Replay,
    ) -> u64 {
        let d = &mut self.pending[e * self.n_uavs + i];
        let rows = match previous {
            Some(choice) => {
                replay.push(&d.start_obs, &[choice], d.ret, d.discount, o_i);
                1
            }
            None => 0,
        };
        d.start(o_i);
        rows
    }

    fn rewarded(&mut self, e: usize, rewards: &[f64]) {
        for (i, &r) in rewards.iter().enumerate() {
            self.pending[e * self.n_uavs + i].add(r, self.gamma);
        }
    }

    fn truncated(
        &mut self,
        e: usize,
        env: &Env,
        policy: &OptionPolicy,
        replay: &mut Replay,
    ) -> u64 {
        for i in 0..self.n_uavs {
            env.observation(i, &mut self.obs);
            let choice = policy.choice(i).expect("a decision under way");
            let d = &self.pending[e * self.n_uavs + i];
            replay.push(&d.start_obs, &[choice], d.ret, d.discount, &self.obs);
        }
        self.n_uavs as u64
    }
}

/// Trains for `episodes` episodes in `lab.option_dqn.envs` environments of `spec`, logging each
/// finished episode to `metrics_csv` (the columns every run has). Training episode seeds are
/// those of actor 0 of a MADDPG run of the same seed, disjoint from the evaluation's.
pub fn train(
    c: &Config,
    spec: &EnvSpec,
    run_seed: u64,
    episodes: u64,
    metrics_csv: &Path,
    progress: &mut dyn FnMut(u64, &Totals),
) -> io::Result<Trained> {
    let o = LabConfig::of(c).option_dqn;
    let env = Env::with_spec(c, spec);
    let credit = Independent {
        n_uavs: env.dims.n_uavs,
        gamma: o.gamma,
        pending: vec![OptionReturn::new(env.dims.obs); o.envs * env.dims.n_uavs],
        obs: vec![0.0; env.dims.obs],
    };
    run(c, spec, run_seed, episodes, metrics_csv, progress, credit)
}

/// The training loop of the option learners: `lab.option_dqn.envs` environments stepped
/// together, ε-greedy choices, rows written by `credit`, `updates_per_decision` double-DQN
/// updates per row once `learning_starts` rows are in, and the new Q copied to the policies.
pub(crate) fn run(
    c: &Config,
    spec: &EnvSpec,
    run_seed: u64,
    episodes: u64,
    metrics_csv: &Path,
    progress: &mut dyn FnMut(u64, &Totals),
    mut credit: impl Credit,
) -> io::Result<Trained> {
    let o = LabConfig::of(c).option_dqn;
    let started = Instant::now();
    let mut init = rng(run_seed, Stream::Init, 0);
    let mut envs: Vec<Env> = (0..o.envs).map(|_| Env::with_spec(c, spec)).collect();
    let (n_uavs, obs_dim) = (envs[0].dims.n_uavs, envs[0].dims.obs);
    let mut sizes = vec![obs_dim];
    sizes.extend(&o.hidden);
    sizes.push(Targets::new(c).len());
    let q = Mlp::new(
        MlpShape {
            sizes,
            head: Head::Linear,
        },
        &mut init,
    );
    let mask = o.mask_active_cells.then(|| {
        spec.obs
            .range(CellStates::NAME)
            .expect("o_i has the cell states")
    });
    let mut learner = Learner::new(q.clone(), &o, Targets::new(c), mask);
    let mut policies: Vec<OptionPolicy> = (0..o.envs)
        .map(|_| {
            let mut p = OptionPolicy::new(c, &o, q.clone());
            p.fixed_steps = credit.fixed_steps();
            p
        })
        .collect();
    let mut replay = Replay::new(o.buffer, credit.agents(), obs_dim);
    let mut sample_rng = rng(run_seed, Stream::Replay, 0);
    let mut metrics = MetricsWriter::open(metrics_csv)?;
    let mut totals = Totals::new();
    let mut acc = vec![EpisodeAccumulator::default(); o.envs];
    let mut actions = vec![Action::default(); n_uavs];
    let (mut started_episodes, mut finished, mut rows, mut updates) = (0u64, 0u64, 0u64, 0u64);
    let reset = |env: &mut Env, p: &mut OptionPolicy, k: u64| {
        env.reset(train_episode_seed(run_seed, 0, k));
        p.reset(
            env,
            uavnes_shared::streams::seed_of(run_seed, Stream::Exploration, k),
        );
    };
    for (env, p) in envs.iter_mut().zip(&mut policies) {
        reset(env, p, started_episodes);
        started_episodes += 1;
    }
    while finished < episodes {
        for e in 0..o.envs {
            let (env, p) = (&mut envs[e], &mut policies[e]);
            p.draw = Draw::EpsilonGreedy(epsilon_at(&o, finished, episodes));
            p.act_with(env, &mut actions, |i, previous, o_i| {
                rows += credit.decided(e, i, previous, o_i, &mut replay);
            });
            let info = env.step(&actions);
            acc[e].add(&info);
            credit.rewarded(e, env.rewards());
            if info.done {
                rows += credit.truncated(e, env, p, &mut replay);
                finished += 1;
                metrics.write(
                    finished,
                    0,
                    &acc[e].finish(),
                    &mut totals,
                    updates,
                    started.elapsed().as_secs_f64(),
                )?;
                progress(finished, &totals);
                acc[e] = EpisodeAccumulator::default();
                if finished >= episodes {
                    break;
                }
                reset(env, p, started_episodes);
                started_episodes += 1;
            }
        }
        let due =
            (rows.saturating_sub(o.learning_starts as u64) as f64 * o.updates_per_decision) as u64;
        if replay.len() >= o.batch_size.max(o.learning_starts.min(o.buffer)) {
            while updates < due {
                let loss = learner.update(&replay, &mut sample_rng);
                let mut stats = UpdateStats::default();
                stats.push(loss, f32::NAN, f32::NAN);
                totals.add_update(&stats);
                updates += 1;
            }
            for p in &mut policies {
                p.q.params_mut().copy_from_slice(learner.online.params());
            }
        }
    }
    metrics.sync()?;
    let mut policy = OptionPolicy::new(c, &o, learner.online);
    policy.fixed_steps = credit.fixed_steps();
    Ok(Trained {
        policy,
        episodes: finished,
        updates,
        wall_s: started.elapsed().as_secs_f64(),
    })
}

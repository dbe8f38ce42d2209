//! An actor's unit of work: step its VecEnv with the decentralised policies plus OU noise and
//! write one transition row per env, in the shared row layout, wherever the caller says
//! (straight into a loaned shared-memory slice, or a Vec in process).

use std::collections::VecDeque;

use crate::noise::OuNoise;
use crate::policy::ActorNets;
use uavnes_envsim::evaluation::{EpisodeAccumulator, EpisodeStats};
use uavnes_envsim::{Action, EnvSpec, StepInfo, VecEnv};
use uavnes_shared::dims::ACTION_DIM;
use uavnes_shared::streams::{Stream, StreamRng, rng, seed_of};
use uavnes_shared::{Config, RowLayout};

/// The training episode seed of an actor's `k`-th episode: disjoint across actors and from
/// evaluation seeds (which start at 2^62).
pub fn train_episode_seed(run_seed: u64, actor_id: u32, k: u64) -> u64 {
    seed_of(
        run_seed,
        Stream::Episode,
        (u64::from(actor_id) << 40) | (k & ((1 << 40) - 1)),
    )
}

pub struct Rollout {
    layout: RowLayout,
    venv: VecEnv,
    noise: Vec<OuNoise>,
    rng: StreamRng,
    run_seed: u64,
    actor_id: u32,
    episodes_started: u64,
    explore: bool,
    /// γ, for the row's return Σ_{m<n} γ^m r_{t+m} and its bootstrap discount γ^m.
    gamma: f64,
    /// n steps per row (`maddpg.n_step`).
    n_step: usize,
    /// Per env, the rows of its last steps still gathering rewards (oldest first), and the
    /// finished rows not yet handed out (n-step windows: docs/architecture.md).
    open: Vec<VecDeque<Vec<f32>>>,
    ready: Vec<VecDeque<Vec<f32>>>,
    /// Row buffers for reuse, so that a step allocates nothing once warm.
    spare: Vec<Vec<f32>>,
    /// Each env's last step's rewards r_t, per agent, as f32.
    step_reward: Vec<Vec<f32>>,
    /// Current s and o_1..o_N of each env, contiguous as in a row.
    state: Vec<Vec<f32>>,
    obs: Vec<Vec<f32>>,
    acc: Vec<EpisodeAccumulator>,
    actions: Vec<Action>,
    raw: Vec<[f32; 3]>,
    infos: Vec<StepInfo>,
}

impl Rollout {
    /// `n_envs` environments of `spec`, writing rows of `layout`.
    pub fn new(
        c: &Config,
        spec: &EnvSpec,
        layout: RowLayout,
        actor_id: u32,
        run_seed: u64,
        n_envs: usize,
    ) -> Rollout {
        let d = layout.dims;
        let mut r = Rollout {
            venv: VecEnv::new(c, spec, n_envs),
            noise: (0..n_envs)
                .map(|_| OuNoise::new(&c.noise, d.n_uavs * ACTION_DIM, c.episode.dt_s))
                .collect(),
            rng: rng(run_seed, Stream::Exploration, u64::from(actor_id)),
            run_seed,
            actor_id,
            episodes_started: 0,
            explore: true,
            gamma: c.maddpg.gamma,
            n_step: c.maddpg.n_step as usize,
            open: vec![VecDeque::new(); n_envs],
            ready: vec![VecDeque::new(); n_envs],
            spare: Vec::new(),
            step_reward: vec![vec![0.0; d.n_uavs]; n_envs],
            state: vec![vec![0.0; layout.state.len()]; n_envs],
            obs: vec![vec![0.0; d.n_uavs * d.obs]; n_envs],
            acc: vec![EpisodeAccumulator::default(); n_envs],
            actions: vec![Action::default(); n_envs * d.n_uavs],
            raw: vec![[0.0; 3]; d.n_uavs],
            infos: vec![StepInfo::default(); n_envs],
            layout,
        };
        for e in 0..n_envs {
            r.start_episode(e);
        }
        r
    }

    fn start_episode(&mut self, e: usize) {
        let seed = train_episode_seed(self.run_seed, self.actor_id, self.episodes_started);
        self.episodes_started += 1;
        self.venv.reset(e, seed);
        self.noise[e].reset();
        self.acc[e] = EpisodeAccumulator::default();
        let env = self.venv.env(e);
        if !self.state[e].is_empty() {
            env.global_state(&mut self.state[e]);
        }
        env.observations(&mut self.obs[e]);
    }

    /// Steps per batch of at most `max_rows` rows (one row per env per step).
    pub fn steps_per_batch(&self, max_rows: usize) -> usize {
        (max_rows / self.venv.len()).max(1)
    }

    pub fn n_envs(&self) -> usize {
        self.venv.len()
    }

    /// Values per row.
    pub fn row_len(&self) -> usize {
        self.layout.len
    }

    /// Exploration noise on or off (the learner turns it off after a configured episode).
    pub fn set_explore(&mut self, on: bool) {
        self.explore = on;
    }

    pub fn sigma(&self) -> f64 {
        self.noise[0].sigma()
    }

    /// Acts and steps every env once and writes one row per env into `rows` (n_envs × row
    /// len, any initial content). Episodes that ended are pushed to `finished` and restarted.
    ///
    /// With `maddpg.n_step` n > 1 the row handed out is the oldest finished one: step t's row
    /// is complete n steps later, and at the episode's end its last n − 1 rows complete at
    /// once, to be handed out during the next episode's first n − 1 steps, when no row
    /// completes. Only the run's first n − 1 steps find none waiting; each then hands out its
    /// own one-step row (the one-step target, γ_row = γ), and still gets its n-step row later.
    pub fn step(
        &mut self,
        nets: &mut ActorNets,
        rows: &mut [f32],
        finished: &mut Vec<EpisodeStats>,
    ) {
        let l = self.layout.clone();
        let d = l.dims;
        let n = d.n_uavs;
        assert_eq!(rows.len(), self.venv.len() * l.len, "rows buffer");
        for e in 0..self.venv.len() {
            let mut row = self.spare.pop().unwrap_or_else(|| vec![0.0; l.len]);
            for i in 0..n {
                nets.act(
                    i,
                    &self.obs[e][i * d.obs..(i + 1) * d.obs],
                    &mut self.raw[i],
                );
            }
            if self.explore {
                let noise = self.noise[e].sample(&mut self.rng);
                for i in 0..n {
                    for k in 0..ACTION_DIM {
                        self.raw[i][k] =
                            (self.raw[i][k] + noise[i * ACTION_DIM + k] as f32).clamp(-1.0, 1.0);
                    }
                }
            }
            let limits = self.venv.env(e).limits;
            for i in 0..n {
                self.actions[e * n + i] = limits.from_tanh(self.raw[i]);
                row[l.agent_action(i)].copy_from_slice(&self.raw[i]);
            }
            row[l.state.clone()].copy_from_slice(&self.state[e]);
            row[l.obs.clone()].copy_from_slice(&self.obs[e]);
            self.open[e].push_back(row);
        }
        self.venv.step(&self.actions, &mut self.infos);
        for e in 0..self.venv.len() {
            let env = self.venv.env(e);
            for (rf, r) in self.step_reward[e].iter_mut().zip(env.rewards()) {
                *rf = *r as f32;
            }
            self.acc[e].add(&self.infos[e]);
        }
        let gamma = self.gamma;
        for e in 0..self.venv.len() {
            let done = self.infos[e].done;
            // R += γ^m r_{t+m}: the newest row (m = 0) takes this step's reward as it is.
            let open = &mut self.open[e];
            let newest = open.len() - 1;
            for (at, row) in open.iter_mut().enumerate() {
                let m = newest - at;
                let scale = gamma.powi(m as i32);
                for (r, add) in row[l.reward.clone()].iter_mut().zip(&self.step_reward[e]) {
                    *r = if m == 0 {
                        *add
                    } else {
                        *r + (scale * f64::from(*add)) as f32
                    };
                }
            }
            let complete = if done {
                open.len()
            } else {
                usize::from(open.len() == self.n_step)
            };
            // s' and o' as the env is now (a new episode's reset replaces them below).
            let env = self.venv.env(e);
            if !self.state[e].is_empty() {
                env.global_state(&mut self.state[e]);
            }
            env.observations(&mut self.obs[e]);
            let next = (&self.state[e][..], &self.obs[e][..]);
            for _ in 0..complete {
                let mut row = open.pop_front().expect("a complete row");
                let span = open.len() + 1;
                finish_row(&l, &mut row, next, gamma.powi(span as i32), done);
                self.ready[e].push_back(row);
            }
            let out = &mut rows[e * l.len..(e + 1) * l.len];
            match self.ready[e].pop_front() {
                Some(row) => {
                    out.copy_from_slice(&row);
                    self.spare.push(row);
                }
                None => {
                    // The run's first n − 1 steps: this step's own one-step row.
                    let newest = self.open[e].back().expect("this step's row");
                    out.copy_from_slice(newest);
                    finish_row(&l, out, next, gamma, done);
                }
            }
            if done {
                finished.push(self.acc[e].finish());
                self.start_episode(e);
            }
        }
    }
}

/// Writes what a row learns at its window's end: s' and o' (`next`, the env as it is now),
/// γ_row and done.
fn finish_row(l: &RowLayout, row: &mut [f32], next: (&[f32], &[f32]), discount: f64, done: bool) {
    row[l.next_state.clone()].copy_from_slice(next.0);
    row[l.next_obs.clone()].copy_from_slice(next.1);
    row[l.discount] = discount as f32;
    row[l.done] = if done { 1.0 } else { 0.0 };
}

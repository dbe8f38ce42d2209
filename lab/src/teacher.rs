//! The claim rule as a policy of o_i alone, T(o_i), and the actor-loss term that pulls each
//! μ_i towards it where the critic rates it higher (`lab.teacher_weight`, the presets
//! `teacher` and `climb`).
//!
//! T reads the claimed target that `lab.claim` appends, flies there at up to v_max, hovers, and
//! transmits at P = clamp(users / [`USERS_AT_FULL_POWER`], [`MIN_POWER_FRACTION`], 1)·P_max, in
//! the actor's tanh action space (`Limits::from_tanh`). With no claim it hovers at the least
//! power. When o_i also carries the climb's velocity (`lab.climb`), it flies that instead, at
//! the power the climb assumed (the equal share of the sum power).

use crate::claim::ClaimPart;
use crate::climb::ClimbPart;
use std::ops::Range;
use uavnes_envsim::observation::ObsLayout;
use uavnes_envsim::{Action, Env, Policy};
use uavnes_learner::actor_loss::{ActorLossTerm, TermInput};
use uavnes_shared::Config;
use uavnes_shared::dims::ACTION_DIM;
use uavnes_shared::nn::Cache;

/// Users of the claimed cell at which the teacher transmits at P_max (the best of
/// `examples/local_heuristic.rs`).
pub const USERS_AT_FULL_POWER: f64 = 4.0;
/// The teacher's least power, as a fraction of P_max (also with no claim).
pub const MIN_POWER_FRACTION: f64 = 0.1;

/// T(o_i).
#[derive(Debug, Clone, PartialEq)]
pub struct ClaimTeacher {
    claim: ClaimPart,
    /// Where the claim sits in o_i.
    at: Range<usize>,
    /// v_max·Δt: the farthest one step goes (m).
    step_reach_m: f64,
    /// With the climb in o_i: where its velocity sits, and the power the climb assumed, in
    /// tanh units. The teacher then flies the climb's velocity at that power.
    climb: Option<(Range<usize>, f32)>,
}

impl ClaimTeacher {
    /// None unless o_i (laid out as `obs`) carries the claim.
    pub fn new(c: &Config, obs: &ObsLayout, claim: ClaimPart) -> Option<ClaimTeacher> {
        let power = 2.0 * c.uav.sum_power_fraction - 1.0;
        Some(ClaimTeacher {
            claim,
            at: obs.range(ClaimPart::NAME)?,
            step_reach_m: c.uav.v_max_mps * c.episode.dt_s,
            climb: obs.range(ClimbPart::NAME).map(|r| (r, power as f32)),
        })
    }

    /// T(o_i) ∈ [−1, 1]³.
    pub fn action(&self, o_i: &[f32]) -> [f32; 3] {
        let Some((d, users)) = self.claim.target(&o_i[self.at.clone()]) else {
            return [0.0, 0.0, (2.0 * MIN_POWER_FRACTION - 1.0) as f32];
        };
        if let Some((at, power)) = &self.climb {
            let v = &o_i[at.clone()];
            return [v[0], v[1], *power];
        }
        // The fraction of this step's reach that lands on the target, at most all of it.
        let s = 1.0 / d[0].hypot(d[1]).max(self.step_reach_m);
        let power = (users / USERS_AT_FULL_POWER).clamp(MIN_POWER_FRACTION, 1.0);
        [
            (d[0] * s) as f32,
            (d[1] * s) as f32,
            (2.0 * power - 1.0) as f32,
        ]
    }
}

/// [`ClaimTeacher`] as a policy: every UAV acts T(o_i) on its own observation. It evaluates
/// the rule alone, as the actors see it (`examples/local_heuristic.rs`, the climb's test).
#[derive(Debug, Clone)]
pub struct TeacherPolicy {
    teacher: ClaimTeacher,
    o_i: Vec<f32>,
}

impl TeacherPolicy {
    pub fn new(teacher: ClaimTeacher, obs_len: usize) -> TeacherPolicy {
        TeacherPolicy {
            teacher,
            o_i: vec![0.0; obs_len],
        }
    }
}

impl Policy for TeacherPolicy {
    fn name(&self) -> &str {
        "teacher"
    }

    fn reset(&mut self, _env: &Env, _seed: u64) {}

    fn act(&mut self, env: &Env, actions: &mut [Action]) {
        for (i, a) in actions.iter_mut().enumerate() {
            env.observation(i, &mut self.o_i);
            *a = env.limits.from_tanh(self.teacher.action(&self.o_i));
        }
    }
}

/// λ_T (1/B) Σ_b m_b ‖μ_i(o_i) − T(o_i)‖² added to J_i, m_b = 1 where Q_i rates T(o_i) above
/// μ_i(o_i) (the Q-filter of Nair et al. 2018: the teacher pulls only where the critic rates
/// it better).
#[derive(Debug, Clone)]
pub struct TeacherTerm {
    teacher: ClaimTeacher,
    /// λ_T.
    weight: f32,
    obs_dim: usize,
    a_teacher: Vec<f32>,
    x_teacher: Vec<f32>,
    cache: Cache,
}

impl TeacherTerm {
    pub fn new(teacher: ClaimTeacher, weight: f32, obs_dim: usize) -> TeacherTerm {
        TeacherTerm {
            teacher,
            weight,
            obs_dim,
            a_teacher: Vec::new(),
            x_teacher: Vec::new(),
            cache: Cache::default(),
        }
    }
}

impl ActorLossTerm for TeacherTerm {
    fn add_action_gradient(&mut self, t: &TermInput<'_>, d_a: &mut [f32]) {
        let b = t.q.len();
        self.a_teacher.clear();
        for o in t.obs.chunks_exact(self.obs_dim) {
            self.a_teacher.extend_from_slice(&self.teacher.action(o));
        }
        self.x_teacher.clear();
        self.x_teacher.extend_from_slice(t.x);
        t.critic_input
            .put_actions(&mut self.x_teacher, t.agent, &self.a_teacher);
        let q_teacher = t.critic.forward(&self.x_teacher, b, &mut self.cache);
        // d/da λ_T (1/B) m ‖a − T‖² = 2 λ_T m (a − T) / B.
        let k = 2.0 * self.weight / b as f32;
        for r in (0..b).filter(|&r| q_teacher[r] > t.q[r]) {
            for c in r * ACTION_DIM..(r + 1) * ACTION_DIM {
                d_a[c] += k * (t.actions[c] - self.a_teacher[c]);
            }
        }
    }

    fn clone_box(&self) -> Box<dyn ActorLossTerm> {
        Box::new(self.clone())
    }
}

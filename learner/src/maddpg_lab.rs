//! The afterstate critic input and the teacher's actor-loss term (to move into the lab).

use crate::actor_loss::{ActorLossTerm, TermInput};
use crate::critic_input::CriticInput;
use uavnes_envsim::afterstate::Afterstate;
use uavnes_envsim::claim::ClaimTeacher;
use uavnes_shared::RowLayout;
use uavnes_shared::config::Config;
use uavnes_shared::dims::ACTION_DIM;
use uavnes_shared::nn::{Cache, Mlp};

/// The critics read [o_1..o_N moved by the actions | speeds and closeness | a].
#[derive(Debug, Clone)]
pub struct AfterstateInput {
    af: Afterstate,
}

impl AfterstateInput {
    pub fn from_config(c: &Config) -> Option<AfterstateInput> {
        Afterstate::from_config(c).map(|af| AfterstateInput { af })
    }
}

impl CriticInput for AfterstateInput {
    fn width(&self) -> usize {
        self.af.input_len()
    }

    fn n_agents(&self) -> usize {
        (self.af.input_len() - self.af.actions_at()) / ACTION_DIM
    }

    fn hidden_columns(&self) -> Vec<usize> {
        self.af.velocity_columns().collect()
    }

    fn current(&self, l: &RowLayout, row: &[f32], x: &mut [f32]) {
        let ctx = self.af.context_len();
        x[..ctx].copy_from_slice(&row[l.obs.clone()]);
        x[self.af.actions_at()..].copy_from_slice(&row[l.action.clone()]);
        self.af.fill(x);
    }

    fn next(&self, l: &RowLayout, row: &[f32], x: &mut [f32]) {
        let ctx = self.af.context_len();
        x[..ctx].copy_from_slice(&row[l.next_obs.clone()]);
        // o' is the afterstate of zero actions, from which put_actions moves to a'.
        x[self.af.actions_at()..].fill(0.0);
    }

    /// Moves agent j in each row's observations from the old action's afterstate to the new
    /// one's, and rewrites its features.
    fn put_actions(&self, x: &mut [f32], j: usize, actions: &[f32]) {
        let b = actions.len() / ACTION_DIM;
        if b == 0 {
            return;
        }
        let a_at = self.af.actions_at();
        let at = j * ACTION_DIM;
        for (row, a) in x
            .chunks_exact_mut(x.len() / b)
            .zip(actions.chunks_exact(ACTION_DIM))
        {
            let (ctx, row_actions) = row.split_at_mut(a_at);
            let old = &mut row_actions[at..at + ACTION_DIM];
            let (ctx, features) = ctx.split_at_mut(self.af.context_len());
            self.af.act(ctx, j, old, a);
            old.copy_from_slice(a);
            self.af.agent_features(ctx, j, row_actions, features);
        }
    }

    /// ∂Q/∂a_j = ∂Q/∂a_j's own columns (the power's) + the part through the moved observation
    /// and the features.
    fn action_gradient(
        &self,
        critic: &Mlp,
        cache: &mut Cache,
        d_q: &[f32],
        x: &[f32],
        j: usize,
        (d_a, d_x): (&mut [f32], &mut Vec<f32>),
    ) {
        let xw = self.width();
        d_x.resize(x.len(), 0.0);
        critic.backward_input(cache, d_q, 0..xw, d_x);
        let a_cols = self.action_columns(j);
        let rows = x.chunks_exact(xw).zip(d_x.chunks_exact(xw));
        for ((x, g), d_a) in rows.zip(d_a.chunks_exact_mut(ACTION_DIM)) {
            d_a.copy_from_slice(&g[a_cols.clone()]);
            self.af.chain(x, g, j, d_a);
        }
    }

    fn clone_box(&self) -> Box<dyn CriticInput> {
        Box::new(self.clone())
    }
}

/// λ_T (1/B) Σ_b m_b ‖μ_i(o_i) − T(o_i)‖² added to J_i, m_b = 1 where Q_i rates T(o_i) above
/// μ_i(o_i) (the Q-filter of Nair et al. 2018).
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
    pub fn from_config(c: &Config, obs_dim: usize) -> Option<TeacherTerm> {
        let weight = c.maddpg.teacher_weight as f32;
        let teacher = ClaimTeacher::from_config(c).filter(|_| weight > 0.0)?;
        Some(TeacherTerm {
            teacher,
            weight,
            obs_dim,
            a_teacher: Vec::new(),
            x_teacher: Vec::new(),
            cache: Cache::default(),
        })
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::maddpg::Maddpg;
    use crate::replay::SampleBatch;
    use rand::{Rng, SeedableRng};
    use uavnes_shared::config::ConfigBuilder;
    use uavnes_shared::nn::Scratch;
    use uavnes_shared::streams::StreamRng;

    fn random_batch(
        l: &RowLayout,
        c: &Config,
        rng: &mut impl Rng,
        b: usize,
        reward: impl Fn(&[f32]) -> f32,
    ) -> SampleBatch {
        let mut batch = SampleBatch::default();
        for _ in 0..b {
            let mut row: Vec<f32> = (0..l.len)
                .map(|_| rng.random::<f32>() * 2.0 - 1.0)
                .collect();
            row[l.discount] = c.maddpg.gamma as f32;
            let r = reward(&row);
            for i in 0..l.dims.n_uavs {
                row[l.reward.start + i] = r;
            }
            batch.rows.extend(row);
        }
        batch.weights = vec![1.0; b];
        batch.indices = vec![0; b];
        batch.keys = vec![0; b];
        batch.probabilities = vec![1.0 / b as f64; b];
        batch
    }

    fn max_diff(a: &[f32], b: &[f32]) -> f32 {
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f32::max)
    }

    fn teacher_config(teacher_weight: f64, critic_lr: f64) -> Config {
        ConfigBuilder::new()
            .set("users.count=10")
            .set("layout.rings=0")
            .set("maddpg.gamma=0.0")
            .set("maddpg.actor_hidden=[32]")
            .set("maddpg.critic_hidden=[32]")
            .set("maddpg.actor_lr=1e-3")
            .set(&format!("maddpg.critic_lr={critic_lr}"))
            .set("observation.claim=true")
            .set("observation.offset_scale_m=50")
            .set(&format!("maddpg.teacher_weight={teacher_weight}"))
            .build()
            .unwrap()
    }

    /// Actor 0 after one update on `batch` with a frozen critic, with and without the teacher;
    /// `blind`: critic 0's first-layer weights of a_0 are zero, so Q_0 cannot tell T from μ_0.
    fn actor_0_with_and_without_teacher(blind: bool, batch: &SampleBatch) -> (Vec<f32>, Vec<f32>) {
        let run = |weight: f64| {
            let c = teacher_config(weight, 1e-30);
            let l = RowLayout::from_config(&c);
            let mut m = Maddpg::new(&c, l.clone(), &mut StreamRng::seed_from_u64(8));
            if blind {
                let n_in = m.critics[0].net.n_in();
                let a0 = l.dims.n_uavs * l.dims.obs;
                let hidden = m.critics[0].net.layer(0).1.len();
                let w = m.critics[0].net.params_mut();
                for o in 0..hidden {
                    w[o * n_in + a0..o * n_in + a0 + ACTION_DIM].fill(0.0);
                }
            }
            m.update(batch, &mut Vec::new()).unwrap();
            m.actors[0].net.params().to_vec()
        };
        (run(1.0), run(0.0))
    }

    #[test]
    fn the_teacher_pulls_only_where_the_critic_rates_it_higher() {
        let c = teacher_config(1.0, 1e-30);
        let l = RowLayout::from_config(&c);
        let mut rng = StreamRng::seed_from_u64(6);
        let batch = random_batch(&l, &c, &mut rng, 64, |_| 0.1);
        let (with, without) = actor_0_with_and_without_teacher(true, &batch);
        assert_eq!(
            max_diff(&with, &without),
            0.0,
            "Q_0 rates T and μ_0 alike: the filter must let no row through"
        );
        let (with, without) = actor_0_with_and_without_teacher(false, &batch);
        assert!(
            max_diff(&with, &without) > 1e-5,
            "a critic that sees a_0 rates T higher on some rows"
        );
    }

    /// Mean ‖μ_0(o) − T(o)‖ over fresh rows after `updates` updates on rows that pay
    /// −‖a_0 − T(o_0)‖², so the critic rates T best and the filter lets the teacher pull.
    fn distance_to_teacher(teacher_weight: f64, updates: usize) -> f32 {
        let c = teacher_config(teacher_weight, 1e-3);
        let l = RowLayout::from_config(&c);
        let teacher = ClaimTeacher::from_config(&c).unwrap();
        let mut rng = StreamRng::seed_from_u64(3);
        let mut m = Maddpg::new(&c, l.clone(), &mut rng);
        let gap = |row: &[f32], a: &[f32]| {
            let t = teacher.action(&row[l.agent_obs(0)]);
            a.iter().zip(t).map(|(x, y)| (x - y).powi(2)).sum::<f32>()
        };
        let mut pr = Vec::new();
        for _ in 0..updates {
            let batch = random_batch(&l, &c, &mut rng, 32, |row| {
                -gap(row, &row[l.agent_action(0)])
            });
            m.update(&batch, &mut pr).unwrap();
        }
        let test = random_batch(&l, &c, &mut rng, 256, |_| 0.0);
        let net = &m.actors[0].net;
        let mut sc = Scratch::new(net.shape());
        let mut out = [0f32; 3];
        let mut sum = 0.0;
        for r in test.rows.chunks(l.len) {
            net.forward_one(&r[l.agent_obs(0)], &mut sc, &mut out);
            sum += gap(r, &out).sqrt();
        }
        sum / test.len() as f32
    }

    #[test]
    fn the_teacher_pulls_the_actor_towards_its_actions() {
        let start = distance_to_teacher(0.0, 1);
        let alone = distance_to_teacher(0.0, 1500);
        let taught = distance_to_teacher(5.0, 1500);
        assert!(
            taught < 0.8 * alone && taught < 0.6 * start,
            "‖μ_0 − T‖: at the start {start}, after 1500 updates by the critic alone {alone}, with the teacher {taught}"
        );
    }

    fn afterstate_config() -> Config {
        ConfigBuilder::new()
            .set("users.count=10")
            .set("maddpg.gamma=0.0")
            .set("layout.rings=0")
            .set("maddpg.actor_hidden=[16]")
            .set("maddpg.critic_hidden=[32]")
            .set("maddpg.actor_lr=1e-3")
            .set("maddpg.critic_afterstate=true")
            .build()
            .unwrap()
    }

    /// With the afterstate, on rows that pay −x'_0 (UAV 0's x after its move, as the critics
    /// read it) the actor learns to fly towards −x, although no critic weighs the raw velocity:
    /// the heading's worth reaches μ_0 through the moved position only.
    #[test]
    fn with_the_afterstate_the_actor_heads_where_the_moved_position_pays() {
        let c = afterstate_config();
        let input = AfterstateInput::from_config(&c).unwrap();
        let move_per_unit = c.uav.v_max_mps * c.episode.dt_s
            / uavnes_envsim::layout::Layout::new(&c.layout).half_width_m;
        let l = RowLayout::from_config(&c);
        let mut rng = StreamRng::seed_from_u64(11);
        let mut m = Maddpg::new(&c, l.clone(), &mut rng);
        let o = vec![0.1f32; l.dims.obs];
        let x_of = |m: &Maddpg| {
            let net = &m.actors[0].net;
            let mut a = [0f32; 3];
            net.forward_one(&o, &mut Scratch::new(net.shape()), &mut a);
            a[0]
        };
        let before = x_of(&m);
        let mut priorities = Vec::new();
        for _ in 0..1500 {
            let batch = random_batch(&l, &c, &mut rng, 64, |row| {
                let x = row[l.agent_obs(0).start];
                let a_x = row[l.action.start];
                -(x + a_x * move_per_unit as f32) * 10.0
            });
            m.update(&batch, &mut priorities).unwrap();
        }
        let after = x_of(&m);
        assert!(
            after < -0.5 && after < before - 0.5,
            "a_x {before} → {after}"
        );
        // No critic or target reads the raw velocities.
        let columns = input.hidden_columns();
        for q in &m.critics {
            for net in [&q.net, &q.target] {
                let (w, _) = net.layer(0);
                for row in w.chunks_exact(net.n_in()) {
                    assert!(columns.iter().all(|&c| row[c] == 0.0));
                }
            }
        }
    }

    /// put_actions moves agent j from its old action's afterstate to the new one's: the row it
    /// leaves is the row built from scratch for the new joint action, features included.
    #[test]
    fn putting_an_action_gives_the_afterstate_row_of_the_new_joint_action() {
        let c = afterstate_config();
        let input = AfterstateInput::from_config(&c).unwrap();
        let d = RowLayout::from_config(&c).dims;
        let mut rng = StreamRng::seed_from_u64(3);
        let mut uniform = |len: usize| -> Vec<f32> {
            (0..len).map(|_| rng.random::<f32>() * 2.0 - 1.0).collect()
        };
        let n = d.n_uavs;
        for _ in 0..20 {
            let obs = uniform(n * d.obs);
            let old = uniform(n * ACTION_DIM);
            let j = 1;
            let new_j = uniform(ACTION_DIM);
            let mut moved = Vec::new();
            input.af.critic_row(&obs, &old, &mut moved);
            input.put_actions(&mut moved, j, &new_j);
            let mut new = old.clone();
            new[j * ACTION_DIM..(j + 1) * ACTION_DIM].copy_from_slice(&new_j);
            let mut scratch = Vec::new();
            input.af.critic_row(&obs, &new, &mut scratch);
            assert_eq!(moved.len(), scratch.len());
            for (k, (x, y)) in moved.iter().zip(&scratch).enumerate() {
                assert!(
                    (x - y).abs() < 1e-5,
                    "column {k}: put {x}, from scratch {y}"
                );
            }
        }
    }
}

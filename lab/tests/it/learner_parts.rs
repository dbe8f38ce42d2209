//! The lab's learner parts in MADDPG's update: the teacher pulls only where the critic rates
//! it higher and brings μ_i towards T; with the afterstate, the heading's worth reaches μ_i
//! through the moved position, and putting an action in gives the afterstate row of the new
//! joint action.

use rand::{Rng, SeedableRng};
use uavnes_lab::afterstate::{Afterstate, AfterstateInput};
use uavnes_learner::critic_input::CriticInput;
use uavnes_learner::maddpg::Maddpg;
use uavnes_learner::replay::SampleBatch;
use uavnes_shared::dims::ACTION_DIM;
use uavnes_shared::nn::Scratch;
use uavnes_shared::streams::StreamRng;
use uavnes_shared::{Config, RowLayout};
use uavnes_testkit::{max_diff, random_batch};

/// MADDPG of `c` as the lab builds it.
fn maddpg(c: &Config, rng: &mut StreamRng) -> Maddpg {
    let ext = uavnes_lab::EXTENSIONS;
    let spec = ext.spec(c);
    let parts = (ext.learner)(c, &spec.layout, &spec.env);
    Maddpg::with_parts(c, spec.layout, parts.critic_input, parts.actor_terms, rng)
}

fn layout(c: &Config) -> RowLayout {
    uavnes_lab::EXTENSIONS.spec(c).layout
}

fn teacher_config(teacher_weight: f64, critic_lr: f64) -> Config {
    uavnes_lab::config_builder()
        .set("users.count=10")
        .set("layout.rings=0")
        .set("maddpg.gamma=0.0")
        .set("maddpg.actor_hidden=[32]")
        .set("maddpg.critic_hidden=[32]")
        .set("maddpg.actor_lr=1e-3")
        .set(&format!("maddpg.critic_lr={critic_lr}"))
        .set("lab.claim=true")
        .set("lab.offset_scale_m=50")
        .set(&format!("lab.teacher_weight={teacher_weight}"))
        .build()
        .unwrap()
}

/// Actor 0 after one update on `batch` with a frozen critic, with and without the teacher;
/// `blind`: critic 0's first-layer weights of a_0 are zero, so Q_0 cannot tell T from μ_0.
fn actor_0_with_and_without_teacher(blind: bool, batch: &SampleBatch) -> (Vec<f32>, Vec<f32>) {
    let run = |weight: f64| {
        let c = teacher_config(weight, 1e-30);
        let l = layout(&c);
        let mut m = maddpg(&c, &mut StreamRng::seed_from_u64(8));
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
    let l = layout(&c);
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
    let l = layout(&c);
    let teacher = uavnes_lab::claim_teacher(&c).unwrap();
    let mut rng = StreamRng::seed_from_u64(3);
    let mut m = maddpg(&c, &mut rng);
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
    uavnes_lab::config_builder()
        .set("users.count=10")
        .set("maddpg.gamma=0.0")
        .set("layout.rings=0")
        .set("maddpg.actor_hidden=[16]")
        .set("maddpg.critic_hidden=[32]")
        .set("maddpg.actor_lr=1e-3")
        .set("lab.critic_afterstate=true")
        .build()
        .unwrap()
}

/// With the afterstate, on rows that pay −x'_0 (UAV 0's x after its move, as the critics
/// read it) the actor learns to fly towards −x, although no critic weighs the raw velocity:
/// the heading's worth reaches μ_0 through the moved position only.
#[test]
fn with_the_afterstate_the_actor_heads_where_the_moved_position_pays() {
    let c = afterstate_config();
    let input = AfterstateInput::new(Afterstate::from_config(&c, &uavnes_lab::env_spec(&c).obs));
    let move_per_unit = c.uav.v_max_mps * c.episode.dt_s
        / uavnes_envsim::layout::Layout::new(&c.layout).half_width_m;
    let l = layout(&c);
    let mut rng = StreamRng::seed_from_u64(11);
    let mut m = maddpg(&c, &mut rng);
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
    let input = AfterstateInput::new(Afterstate::from_config(&c, &uavnes_lab::env_spec(&c).obs));
    let d = layout(&c).dims;
    let mut rng = StreamRng::seed_from_u64(3);
    let mut uniform =
        |len: usize| -> Vec<f32> { (0..len).map(|_| rng.random::<f32>() * 2.0 - 1.0).collect() };
    let n = d.n_uavs;
    for _ in 0..20 {
        let obs = uniform(n * d.obs);
        let old = uniform(n * ACTION_DIM);
        let j = 1;
        let new_j = uniform(ACTION_DIM);
        let mut moved = Vec::new();
        input.map().critic_row(&obs, &old, &mut moved);
        input.put_actions(&mut moved, j, &new_j);
        let mut new = old.clone();
        new[j * ACTION_DIM..(j + 1) * ACTION_DIM].copy_from_slice(&new_j);
        let mut scratch = Vec::new();
        input.map().critic_row(&obs, &new, &mut scratch);
        assert_eq!(moved.len(), scratch.len());
        for (k, (x, y)) in moved.iter().zip(&scratch).enumerate() {
            assert!(
                (x - y).abs() < 1e-5,
                "column {k}: put {x}, from scratch {y}"
            );
        }
    }
}

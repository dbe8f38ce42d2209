//! The environment: one episode of the UAV-assisted network, `reset(seed)` / `step(&actions)`,
//! deterministic for a seed. Nothing in `step` allocates.
//!
//! A step t, in the order `vectors/README.md` fixes: clip the velocities and move (eq. 1), clip
//! and cap the powers (eqs. 2–3), evaluate the radio at the new positions on the fading of step
//! t, which was drawn before the actions were chosen (eqs. 8–12), charge the energy (eqs.
//! 13–16), pay the reward (eq. 27); then advance traffic and cell states to t + 1 and draw its
//! fading.

use crate::action::{Action, Limits, move_uav};
use crate::cells::{CellProcess, CellState};
use crate::channel::ChannelModel;
use crate::energy::{GbsPowerModel, UavEnergyModel};
use crate::layout::{Layout, Xy};
use crate::observation::{ObsScales, View};
use crate::radio::{Coverage, Links, coverage_fraction};
use crate::spec::{EnvSpec, RewardTerm};
use crate::traffic::Traffic;
use crate::users::{place_users, uniform_in};
use rand::SeedableRng;
use uavnes_shared::config::CellMode;
use uavnes_shared::streams::{StreamRng, mix64};
use uavnes_shared::{Config, Dims};

/// The sub-streams of one episode seed: separate, so All-Cell-ON and every policy see the same
/// users and traffic (common random numbers), and fading never shifts the traffic stream.
#[derive(Clone, Copy)]
enum EpisodeStream {
    Placement = 1,
    Traffic = 2,
    Cells = 3,
    UavStart = 4,
    Fading = 5,
}

fn sub_rng(seed: u64, s: EpisodeStream) -> StreamRng {
    StreamRng::seed_from_u64(mix64(seed ^ mix64(s as u64)))
}

/// What one step produced, for the whole fleet.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StepInfo {
    /// C(t) = Σ_i C_i(t).
    pub coverage: f64,
    /// Users whose home cell is not active (the denominator of C_i).
    pub sleeping_users: u32,
    pub covered_users: u32,
    /// Σ_i r_i / N.
    pub mean_reward: f64,
    /// Σ_i E_i, J.
    pub uav_energy_j: f64,
    /// Σ over cells of the EARTH power × Δt, J.
    pub gbs_energy_j: f64,
    /// The same with every cell active at the same loads (the All-Cell-ON reference), J.
    pub all_on_energy_j: f64,
    /// t reached T.
    pub done: bool,
}

/// A state given explicitly (conformance vectors, tools): fading at its mean, no shadowing.
#[derive(Debug, Clone)]
pub struct ExplicitState {
    pub users_xy_m: Vec<Xy>,
    pub demand_mbps: Vec<f64>,
    /// None: the home cells of the layout.
    pub home_cells: Option<Vec<usize>>,
    pub cell_states: Vec<CellState>,
    pub uav_xy_m: Vec<Xy>,
    pub uav_power_w: Vec<f64>,
}

/// Cloning copies the episode with its random streams: a copy steps as the original would
/// (what-if rollouts under common random numbers, `learner/examples/critic_probe.rs`).
#[derive(Clone)]
pub struct Env {
    pub layout: Layout,
    pub channel: ChannelModel,
    pub uav_energy: UavEnergyModel,
    pub gbs_power: GbsPowerModel,
    pub limits: Limits,
    pub dims: Dims,
    e_max_j: f64,
    steps: u32,
    dt_s: f64,
    start_power_w: f64,
    w_coverage: f64,
    w_energy: f64,
    /// o_i's parts and the terms added to the trained rewards (the lab's): [`EnvSpec`].
    spec: EnvSpec,
    reward_term: Option<Box<dyn RewardTerm>>,
    scales: ObsScales,
    users_cfg: uavnes_shared::config::Users,
    mean_channel: bool,

    // The episode.
    seed: u64,
    t: u32,
    users_xy_m: Vec<Xy>,
    home_cell: Vec<usize>,
    /// P_BS · G_ℓj · 10^(−S/10), user-major M × K, W.
    gbs_rx_w: Vec<f64>,
    traffic: Traffic,
    cells: CellProcess,
    uav_xy_m: Vec<Xy>,
    uav_power_w: Vec<f64>,
    rng_traffic: StreamRng,
    rng_cells: StreamRng,
    rng_fading: StreamRng,

    // Derived each step.
    cell_demand_mbps: Vec<f64>,
    cell_load: Vec<f64>,
    needs_service: Vec<bool>,
    /// Per cell: the mean position of its users that need service, and how many they are.
    cell_centroid_xy_m: Vec<Xy>,
    cell_unserved: Vec<u32>,
    links: Links,
    coverage: Coverage,
    rewards: Vec<f64>,
    c_per_uav: Vec<f64>,
    speeds_mps: Vec<f64>,
}

impl Env {
    /// The environment of the paper: its o_i, its reward (eq. 27).
    pub fn new(c: &Config) -> Env {
        Env::with_spec(c, &EnvSpec::paper(c))
    }

    /// With another observation layout or extra reward terms (the lab's).
    pub fn with_spec(c: &Config, spec: &EnvSpec) -> Env {
        let layout = Layout::new(&c.layout);
        let dims = Dims::from_config(c).with_obs(spec.obs.len());
        let uav_energy = UavEnergyModel::new(c);
        let n = c.uav.count as usize;
        let m = c.users.count as usize;
        let k = layout.n_cells();
        let limits = Limits::from_config(c);
        let cells = CellProcess::new(&c.cells, k, layout.sectors_per_site());
        let mut env = Env {
            channel: ChannelModel::new(c),
            e_max_j: uav_energy.e_max_j(),
            uav_energy,
            gbs_power: GbsPowerModel::new(&c.gbs_power),
            limits,
            dims,
            steps: c.episode.steps,
            dt_s: c.episode.dt_s,
            start_power_w: c.uav.start_power_fraction * c.uav.p_max_w,
            w_coverage: c.reward.w_coverage,
            w_energy: c.reward.w_energy,
            spec: spec.clone(),
            reward_term: spec.reward_term.clone(),
            scales: ObsScales::from_config(c),
            users_cfg: c.users.clone(),
            mean_channel: false,
            seed: 0,
            t: 0,
            users_xy_m: Vec::with_capacity(m),
            home_cell: Vec::with_capacity(m),
            gbs_rx_w: Vec::with_capacity(m * k),
            traffic: Traffic::new(&c.traffic),
            cells,
            uav_xy_m: vec![[0.0; 2]; n],
            uav_power_w: vec![0.0; n],
            rng_traffic: StreamRng::seed_from_u64(0),
            rng_cells: StreamRng::seed_from_u64(0),
            rng_fading: StreamRng::seed_from_u64(0),
            cell_demand_mbps: vec![0.0; k],
            cell_load: vec![0.0; k],
            needs_service: Vec::with_capacity(m),
            cell_centroid_xy_m: vec![[0.0; 2]; k],
            cell_unserved: vec![0; k],
            links: Links::default(),
            coverage: Coverage::default(),
            rewards: vec![0.0; n],
            c_per_uav: vec![0.0; n],
            speeds_mps: vec![0.0; n],
            layout,
        };
        env.reserve(m);
        env.reset(0);
        env
    }

    fn reserve(&mut self, m: usize) {
        let n = self.uav_xy_m.len();
        self.links.users.reserve(m);
        self.links.xy_m.reserve(m);
        self.links.demand_bps.reserve(m);
        self.links.gbs_interference_w.reserve(m);
        self.links.fading.reserve(m * n);
        self.links.gain.reserve(m * n);
        self.coverage.uav_of.reserve(m);
        self.coverage.best_rate_bps.reserve(m);
        self.coverage.covered.reserve(m);
        self.coverage.covered_per_uav.reserve(n);
    }

    /// Starts the episode of `seed`: users, traffic, cell states, outage, UAV start positions.
    pub fn reset(&mut self, seed: u64) {
        self.seed = seed;
        self.t = 0;
        self.mean_channel = false;
        let mut place = sub_rng(seed, EpisodeStream::Placement);
        place_users(
            &self.users_cfg,
            &self.layout.area,
            &mut place,
            &mut self.users_xy_m,
        );
        let m = self.users_xy_m.len();
        self.home_cell.clear();
        self.home_cell
            .extend(self.users_xy_m.iter().map(|p| self.layout.home_cell(*p)));
        // Shadowing: one draw per (user, site), shared by the site's sectors.
        let k = self.layout.n_cells();
        let per_site = self.layout.sectors_per_site();
        self.gbs_rx_w.clear();
        for j in 0..m {
            let u = self.users_xy_m[j];
            for site in 0..self.layout.sites_xy_m.len() {
                let shadow = self.channel.shadowing_factor(&mut place);
                for sector in 0..per_site {
                    let cell = &self.layout.cells[site * per_site + sector];
                    let g = self.channel.gbs_gain_lin(
                        self.layout.sites_xy_m[site],
                        cell.boresight_deg,
                        u,
                    );
                    self.gbs_rx_w.push(self.channel.gbs_power_w * g * shadow);
                }
            }
        }
        debug_assert_eq!(self.gbs_rx_w.len(), m * k);
        self.rng_traffic = sub_rng(seed, EpisodeStream::Traffic);
        self.traffic.reset(m, &mut self.rng_traffic);
        // The energy-saving forecast: the class means of each cell's home users.
        self.cell_demand_mbps.iter_mut().for_each(|d| *d = 0.0);
        for j in 0..m {
            self.cell_demand_mbps[self.home_cell[j]] += self.traffic.forecast_mbps(j);
        }
        self.rng_cells = sub_rng(seed, EpisodeStream::Cells);
        self.cells
            .reset(&self.cell_demand_mbps, self.steps, &mut self.rng_cells);
        let mut start = sub_rng(seed, EpisodeStream::UavStart);
        for i in 0..self.uav_xy_m.len() {
            self.uav_xy_m[i] = uniform_in(&self.layout.area, &mut start);
            self.uav_power_w[i] = self.start_power_w;
        }
        self.rng_fading = sub_rng(seed, EpisodeStream::Fading);
        self.refresh();
        self.start_reward_term();
    }

    /// Sets an explicit state with the mean channel (|h̃|² = 1, no shadowing). For the
    /// conformance vectors and for tools that inspect one situation.
    pub fn set_explicit(&mut self, s: &ExplicitState) {
        let m = s.users_xy_m.len();
        assert_eq!(m, self.dims.n_users, "explicit state: user count");
        self.mean_channel = true;
        self.users_xy_m.clone_from(&s.users_xy_m);
        self.home_cell.clear();
        match &s.home_cells {
            Some(h) => self.home_cell.extend_from_slice(h),
            None => self
                .home_cell
                .extend(s.users_xy_m.iter().map(|p| self.layout.home_cell(*p))),
        }
        self.gbs_rx_w.clear();
        for u in &self.users_xy_m {
            for cell in &self.layout.cells {
                let g = self.channel.gbs_gain_lin(
                    self.layout.sites_xy_m[cell.site],
                    cell.boresight_deg,
                    *u,
                );
                self.gbs_rx_w.push(self.channel.gbs_power_w * g);
            }
        }
        self.traffic.reset(m, &mut StreamRng::seed_from_u64(0));
        self.traffic.set_demands(&s.demand_mbps);
        self.cells.set_states(&s.cell_states);
        self.uav_xy_m.clone_from(&s.uav_xy_m);
        self.uav_power_w.clone_from(&s.uav_power_w);
        self.refresh();
        self.start_reward_term();
    }

    /// Derives what the current demands and cell states imply: cell loads, who needs service,
    /// and this step's links with their fading (a number of draws that the episode fixes,
    /// whatever the policy does).
    fn refresh(&mut self) {
        let demand = self.traffic.demand_mbps();
        let states = self.cells.states();
        self.cell_demand_mbps.iter_mut().for_each(|d| *d = 0.0);
        for (j, d) in demand.iter().enumerate() {
            self.cell_demand_mbps[self.home_cell[j]] += d;
        }
        for (l, d) in self.cell_load.iter_mut().zip(&self.cell_demand_mbps) {
            *l = self.channel.load(*d);
        }
        let n = self.uav_xy_m.len();
        let k = self.layout.n_cells();
        self.needs_service.clear();
        self.links.clear(n);
        self.cell_centroid_xy_m
            .iter_mut()
            .for_each(|c| *c = [0.0; 2]);
        self.cell_unserved.iter_mut().for_each(|c| *c = 0);
        for j in 0..self.users_xy_m.len() {
            let home = self.home_cell[j];
            let needs = !states[home].is_active();
            self.needs_service.push(needs);
            if !needs {
                continue;
            }
            let u = self.users_xy_m[j];
            self.cell_unserved[home] += 1;
            let c = &mut self.cell_centroid_xy_m[home];
            c[0] += u[0];
            c[1] += u[1];
            for _ in 0..n {
                let f = if self.mean_channel {
                    1.0
                } else {
                    self.channel.rician_power(&mut self.rng_fading)
                };
                self.links.fading.push(f);
            }
            let rx = &self.gbs_rx_w[j * k..(j + 1) * k];
            let mut interference = 0.0;
            for l in 0..k {
                if states[l].is_active() {
                    let h2 = if self.mean_channel {
                        1.0
                    } else {
                        ChannelModel::rayleigh_power(&mut self.rng_fading)
                    };
                    interference += self.cell_load[l] * rx[l] * h2;
                }
            }
            self.links
                .push_user(j as u32, self.users_xy_m[j], demand[j], interference);
        }
        for (c, &n) in self.cell_centroid_xy_m.iter_mut().zip(&self.cell_unserved) {
            if n > 0 {
                c[0] /= f64::from(n);
                c[1] /= f64::from(n);
            }
        }
        // The UAV gains are computed where they are needed: at the positions after the next
        // move (in `step`), or at candidate positions by a policy that searches (Greedy).
    }

    /// Applies the fleet's actions (physical units) and advances one step. Reports the fleet's
    /// coverage C(t) of problem P1 (eq. 17), E_UAV = Σ_i E_i (eq. 16) and pays r_i (eq. 27).
    pub fn step(&mut self, actions: &[Action]) -> StepInfo {
        let n = self.uav_xy_m.len();
        assert_eq!(actions.len(), n, "one action per UAV");
        for (i, a) in actions.iter().enumerate() {
            let v = self.limits.clip_velocity(a.v_mps);
            self.speeds_mps[i] = v[0].hypot(v[1]);
            self.uav_xy_m[i] = move_uav(&self.layout.area, self.uav_xy_m[i], v, self.dt_s);
            self.uav_power_w[i] = a.power_w;
        }
        self.limits.cap_powers(&mut self.uav_power_w);
        self.links.set_positions(&self.channel, &self.uav_xy_m);
        self.links
            .evaluate(&self.channel, &self.uav_power_w, &mut self.coverage);

        let s = self.links.len();
        let mut info = StepInfo {
            sleeping_users: s as u32,
            covered_users: self.coverage.total_covered(),
            ..StepInfo::default()
        };
        for i in 0..n {
            self.c_per_uav[i] = coverage_fraction(self.coverage.covered_per_uav[i], s);
            info.coverage += self.c_per_uav[i];
        }
        for i in 0..n {
            let e = self
                .uav_energy
                .energy_j(self.speeds_mps[i], self.uav_power_w[i]);
            // Eq. 27: r_i = ω1 C_i − ω2 E_i / E_max (what evaluation reports).
            let energy_term = self.w_energy * e / self.e_max_j;
            let r19 = self.w_coverage * self.c_per_uav[i] - energy_term;
            info.mean_reward += r19 / n as f64;
            info.uav_energy_j += e;
            self.rewards[i] = r19;
        }
        let (gbs, all_on) = self.gbs_energy_j();
        info.gbs_energy_j = gbs;
        info.all_on_energy_j = all_on;

        self.t += 1;
        info.done = self.t >= self.steps;
        self.traffic.step(&mut self.rng_traffic);
        // Cell demands of t + 1 decide wake-ups; `refresh` recomputes them for the loads too.
        self.cell_demand_mbps.iter_mut().for_each(|d| *d = 0.0);
        for (j, d) in self.traffic.demand_mbps().iter().enumerate() {
            self.cell_demand_mbps[self.home_cell[j]] += d;
        }
        self.cells.step(self.t, &self.cell_demand_mbps);
        self.refresh();
        if let Some(mut term) = self.reward_term.take() {
            let mut rewards = std::mem::take(&mut self.rewards);
            term.step(self, &mut rewards);
            self.rewards = rewards;
            self.reward_term = Some(term);
        }
        info
    }

    /// The reward term's potentials of an episode's first state.
    fn start_reward_term(&mut self) {
        if let Some(mut term) = self.reward_term.take() {
            term.start(self);
            self.reward_term = Some(term);
        }
    }

    /// The extra reward term (the lab's), if the spec has one.
    pub fn reward_term(&self) -> Option<&dyn RewardTerm> {
        self.reward_term.as_deref()
    }

    /// (Σ GBS energy, Σ All-Cell-ON energy) of the current step, J.
    pub fn gbs_energy_j(&self) -> (f64, f64) {
        let mut gbs = 0.0;
        let mut all_on = 0.0;
        for (s, load) in self.cells.states().iter().zip(&self.cell_load) {
            let active = self.gbs_power.active_w(*load);
            gbs += if s.is_active() {
                active
            } else {
                self.gbs_power.inactive_w()
            };
            all_on += active;
        }
        (gbs * self.dt_s, all_on * self.dt_s)
    }

    pub fn view(&self) -> View<'_> {
        View {
            layout: &self.layout,
            uav_xy_m: &self.uav_xy_m,
            uav_power_w: &self.uav_power_w,
            users_xy_m: &self.users_xy_m,
            demand_mbps: self.traffic.demand_mbps(),
            needs_service: &self.needs_service,
            cell_states: self.cells.states(),
            cell_centroid_xy_m: &self.cell_centroid_xy_m,
            cell_unserved: &self.cell_unserved,
        }
    }

    /// o_i into `out` (len `dims.obs`).
    pub fn observation(&self, i: usize, out: &mut [f32]) {
        self.spec.obs.write(&self.view(), i, out);
    }

    /// All N observations, agent-major, into `out` (len N·`dims.obs`).
    pub fn observations(&self, out: &mut [f32]) {
        let o = self.dims.obs;
        let view = self.view();
        for i in 0..self.dims.n_uavs {
            self.spec.obs.write(&view, i, &mut out[i * o..(i + 1) * o]);
        }
    }

    /// The global state s into `out` (len `dims.state`).
    pub fn global_state(&self, out: &mut [f32]) {
        self.view().global_state(&self.scales, out);
    }

    /// What this environment is built from: o_i's layout and the reward terms.
    pub fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    pub fn t(&self) -> u32 {
        self.t
    }
    pub fn steps(&self) -> u32 {
        self.steps
    }
    pub fn seed(&self) -> u64 {
        self.seed
    }
    pub fn e_max_j(&self) -> f64 {
        self.e_max_j
    }
    pub fn dt_s(&self) -> f64 {
        self.dt_s
    }
    pub fn users_xy_m(&self) -> &[Xy] {
        &self.users_xy_m
    }
    pub fn home_cells(&self) -> &[usize] {
        &self.home_cell
    }
    pub fn demand_mbps(&self) -> &[f64] {
        self.traffic.demand_mbps()
    }
    pub fn traffic(&self) -> &Traffic {
        &self.traffic
    }
    pub fn cell_states(&self) -> &[CellState] {
        self.cells.states()
    }
    /// True when the last step changed a cell state.
    pub fn cells_changed(&self) -> bool {
        self.cells.changed()
    }
    pub fn cell_load(&self) -> &[f64] {
        &self.cell_load
    }
    /// P_BS · G_ℓj · 10^(−S/10) of every user j and cell ℓ, user-major M × K, W: the GBS
    /// interference of eq. 8 before the load weight and the step's Rayleigh fading.
    pub fn gbs_rx_w(&self) -> &[f64] {
        &self.gbs_rx_w
    }
    pub fn cell_mode_all_on(&self) -> bool {
        self.cells.mode() == CellMode::AllOn
    }
    pub fn needs_service(&self) -> &[bool] {
        &self.needs_service
    }
    pub fn uav_xy_m(&self) -> &[Xy] {
        &self.uav_xy_m
    }
    /// Powers used in the last step (after the cap); the start power before the first step.
    pub fn uav_power_w(&self) -> &[f64] {
        &self.uav_power_w
    }
    /// The links of the current step (fading already drawn): what Greedy searches on.
    pub fn links(&self) -> &Links {
        &self.links
    }
    /// For tests that change what a policy could know of this step's channel.
    #[cfg(test)]
    pub(crate) fn links_mut(&mut self) -> &mut Links {
        &mut self.links
    }
    /// Coverage of the last step.
    pub fn coverage(&self) -> &Coverage {
        &self.coverage
    }
    /// The reward each agent is trained on at the last step: eq. 27's r_i, plus the spec's
    /// reward term (the lab's shaping) when it has one.
    pub fn rewards(&self) -> &[f64] {
        &self.rewards
    }
    /// C_i of the last step.
    pub fn c_per_uav(&self) -> &[f64] {
        &self.c_per_uav
    }
}

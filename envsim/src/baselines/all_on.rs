use super::Policy;
use crate::action::Action;
use crate::env::Env;

/// All-Cell-ON: every cell active, no UAV flies or transmits. The energy reference.
pub struct AllOn;

impl Policy for AllOn {
    fn name(&self) -> &str {
        "all-on"
    }

    fn reset(&mut self, _env: &Env, _seed: u64) {}

    fn act(&mut self, _env: &Env, actions: &mut [Action]) {
        actions.iter_mut().for_each(|a| *a = Action::default());
    }

    fn all_cells_on(&self) -> bool {
        true
    }
}

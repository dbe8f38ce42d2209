//! What several learner tests share.

/// A scenario and networks small enough for a learner test: 2 UAVs, 40 users, 20-step
/// episodes, one hidden layer of 16, a 1 024-row replay. Tests add their batch and rate limits.
pub const TINY_TOML: &str = r#"
[episode]
steps = 20
[users]
count = 40
[uav]
count = 2
[maddpg]
actor_hidden = [16]
critic_hidden = [16]
[replay]
capacity = 1024
"#;

//! The actor's tests, one test binary: the exploration noise, the rollout's rows against the environment stepped by
//! hand, and the actor loop's contract against a scripted learner.

mod noise;
mod rollout;
mod worker;

//! Adam with gradient-norm clipping, and learning-rate schedules.

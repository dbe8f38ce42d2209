//! The multilayer perceptron shared by actors (forward) and the learner (backward).

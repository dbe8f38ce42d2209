//! Prioritized experience replay: a ring of flat rows and a sum-tree.

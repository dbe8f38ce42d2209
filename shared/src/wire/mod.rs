//! iceoryx2 services of a run and their #[repr(C)] headers: one definition for both ends.

//! Studies: many missions, one table. Each flies its missions as real processes (the
//! product, and the acceptance test) or, with `--in-process`, in this one process
//! (bit-identical in lock-step, tens of times faster; see `skein-harness`).
//!
//! - [`mission`]: flying one mission either way, and its gains.
//! - [`setup`]: a study row's scenario as text (the paper's start, pyramid or rings).
//! - [`campaign`]: `skein campaign`, seeded random missions for safety numbers.
//! - [`robustness`]: `skein robustness`, the paper's claims row by row.
//! - [`sweep`]: `skein sweep`, one scenario from many seeds.
//! - [`maneuvers`]: `skein maneuvers`, the ways to steer a formation, side by side.
//! - [`bench_sim`]: `skein bench-sim`, lock-step speed per vehicle model.
//! - [`bench_design`]: `skein bench-design`, the gain designer's time and memory.

pub mod bench_design;
pub mod bench_sim;
pub mod campaign;
pub mod maneuvers;
pub mod mission;
pub mod robustness;
pub mod setup;
pub mod sweep;

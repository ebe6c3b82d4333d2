//! One quadrotor's formation controller.
//!
//! An agent knows only its own row of the gains and what its own sensor reports: the
//! relative positions of its neighbours, in its own frame. It never hears from another
//! agent. Each measurement is answered with one velocity command in the same frame.
//!
//! - [`control`]: the control law (paper's law (2) plus Skein's vertical-offset term),
//!   pure and allocation-free.
//! - [`avoid`]: collision avoidance from the agent's own measurements (the paper's
//!   rotate-the-command scheme, exact, grid and sphere variants), pure and
//!   allocation-free.
//! - [`gridlock`]: noticing that this agent has been stopped by avoidance for long.
//! - [`intake`]: what a measurement must pass before the law sees it (decoding,
//!   addressing, sequence numbers), with drop counters.
//! - [`core`]: one agent without the bus (bytes in, command out), built from an
//!   [`skein_config::AgentConfig`]; the in-process mode runs exactly this.
//! - [`node`]: the Zenoh process around it.

pub mod avoid;
pub mod control;
pub mod core;
pub mod gridlock;
pub mod intake;
pub mod node;

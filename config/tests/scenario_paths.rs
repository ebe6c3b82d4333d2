//! The paths other crates use for scenario types, from outside the crate: the scenario
//! module is split into private section modules, and this fails to compile if a
//! re-export goes missing.

#![allow(unused_imports)]

use std::path::Path;

use skein_config::scenario::{
    AgentOptions, Avoidance, AvoidanceMode, Clock, ClockMode, CommandScale, Disturbance, Downwash, Fault,
    Mission, Mocap, Occlusion, OcclusionStyle, OperatorFault, Quadrotor, Scenario, Sensing, SensingFrame,
    SensingSource, Start, Vehicle, VehicleModel, Wind, Window, Yaw,
};
use skein_config::ConfigError;

#[test]
fn scenario_types_keep_their_paths() {
    let _: fn(&Path) -> Result<skein_config::Scenario, ConfigError> = Scenario::load;
    let _: fn(&Path, &str) -> Result<Scenario, ConfigError> = skein_config::Scenario::parse;
    let _: fn(&Fault) -> String = Fault::describe;
    let _: fn(&Mocap, u32) -> String = Mocap::body_name;
    assert_eq!(AvoidanceMode::Sphere.name(), "sphere");
}

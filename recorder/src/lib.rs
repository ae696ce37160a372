//! Recorder: one MCAP file per session with every topic, readable by Foxglove and the ROS 2 MCAP
//! tools (`ros2msg` schemas, CDR messages that are the payload's raw bytes behind a CDR header).

pub mod calibration_json;
pub mod chunk_check;
pub mod compare;
pub mod fields;
pub mod figures;
pub mod hops;
pub mod reading;
pub mod recording;
pub mod recover;
pub mod report;

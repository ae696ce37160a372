//! Recording I/O: one MCAP file per session with every topic, readable by Foxglove and the ROS 2 MCAP
//! tools (`ros2msg` schemas, CDR messages that are the payload's raw bytes behind a CDR header):
//! the writer the recorder uses, the reader, recovery of a file cut short, the comparison of two
//! recordings and the per-field dump. No plotting and no IPC, so acquisition's replay and the
//! offline tools link it without either.

pub mod calibration_json;
pub mod chunk_check;
pub mod compare;
pub mod fields;
pub mod reading;
pub mod recording;
pub mod recover;

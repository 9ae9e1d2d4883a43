//! The plant simulator (being written).

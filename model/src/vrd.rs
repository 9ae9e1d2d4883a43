//! VRD profile synthesis and direct kinematics (being written).

//! Export of the drum centreline (being written).

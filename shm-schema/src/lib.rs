//! Message types, service names and schema descriptions shared by the cbrc
//! processes over iceoryx2.
//!
//! Not built yet: the [stack] issue fills this crate. Nothing here pretends to
//! work; the crate exists so the workspace has its final shape.

//! The physics of a cable-based robotic crane (CBRC) driven through
//! variable-radius drums (VRDs), after the paper in `shared/paper` and the
//! conventions of `DESIGN.md` §2–§3. Pure: no I/O, no threads, no global state.
//!
//! - [`jet`]: second-order forward-mode differentiation used by every formula.
//! - [`hmcm`]: one horizontal moving cable mechanism: inverse and forward
//!   kinematics, the wound-cable law `g(α)`, transmission ratios, reduced inertia.
//! - [`statics`]: cable tensions, static (eq. 23) and dynamic.
//! - [`elastic`]: cable stretch, stretched position, scale error, compensation.
//! - [`vrd`]: VRD profile synthesis and the direct kinematics of a profile (eq. 5).
//! - [`drum_export`]: the helical centreline of the real drum as CSV, DXF, SVG.
//! - [`config`]: the typed, validated crane configuration (TOML).
//! - [`num`]: numbers shown to people in messages ([`num::Num`]: short, exponent form when huge).

pub mod config;
pub mod drum_export;
pub mod elastic;
pub mod hmcm;
pub mod jet;
pub mod num;
pub mod plant;
pub mod statics;
pub mod vrd;

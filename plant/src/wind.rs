//! Wind loads (15): the plant's are `platform::wind`'s, the model code the controller's wind
//! feed-forward builds its own estimate from (each with its own parameters).

pub use platform::wind::WindCoefficients;

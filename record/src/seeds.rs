//! The rig's random streams: one portable ChaCha8 stream per (seed, purpose), so that a run is
//! reproducible from its scenario and seed and one use of randomness never shifts another
//! (changing the number of wave components does not change the current).
//!
//! Every purpose is named here, once; the numbers are part of the trajectories' identity.

use rand::SeedableRng;
use rand::rngs::ChaCha8Rng;

/// What a stream is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stream {
    /// The plant: current and wind processes (Table 2).
    Environment = 1,
    /// The plant: wave phases (14).
    Waves = 2,
    /// The plant: the gyrocompass's noise and bias random walk (`[sensors.gyro]`).
    Gyro = 3,
    /// The plant: the wind sensor's noise (`[sensors.wind]`).
    WindSensor = 4,
    /// The bridge: faults on the GPS path.
    GpsFaults = 10,
    /// The bridge: faults on the command path.
    CommandFaults = 11,
    /// The bridge: where in each recording playback starts.
    NoiseOffsets = 20,
    /// The rig: the seed of each further position receiver's own GPS path (its own offset
    /// into the recording, its own faults), drawn in the receivers' order (see [`receiver_seed`]).
    ReceiverPaths = 21,
    /// `dp-fuzz`: the mutations of its campaign.
    Fuzz = 90,
}

/// The stream for `purpose` under `seed`.
pub fn rng_for(seed: u64, purpose: Stream) -> ChaCha8Rng {
    let mut key = [0u8; 32];
    key[..8].copy_from_slice(&seed.to_le_bytes());
    key[8..16].copy_from_slice(&(purpose as u64).to_le_bytes());
    ChaCha8Rng::from_seed(key)
}

/// The seed of the `index`-th further position receiver's GPS path (0 = `gnss2`) under
/// `seed`: the primary receiver keeps `seed` itself (today's offsets), each other receiver
/// draws its own from [`Stream::ReceiverPaths`], so adding a receiver never moves another's.
pub fn receiver_seed(seed: u64, index: usize) -> u64 {
    use rand::RngExt;
    let mut r = rng_for(seed, Stream::ReceiverPaths);
    let mut v = r.random::<u64>();
    for _ in 0..index {
        v = r.random::<u64>();
    }
    v
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::RngExt;

    #[test]
    fn streams_are_distinct_and_reproducible() {
        let a = rng_for(16, Stream::Environment).random::<u64>();
        assert_eq!(a, rng_for(16, Stream::Environment).random::<u64>());
        assert_ne!(a, rng_for(16, Stream::Waves).random::<u64>());
        assert_ne!(a, rng_for(17, Stream::Environment).random::<u64>());
    }
}

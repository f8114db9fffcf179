//! Seeding: one `u64` splits into independent, named random streams.
//!
//! Every random source in Kestrel is derived from one root seed. A stream is named
//! (`"actor-init"`, `"exploration"`, `"env"`), so adding a new stream never shifts the
//! numbers an existing stream produces. The derivation is a stable hash (FNV-1a of the
//! name, then SplitMix64 mixing), identical on every platform and release.
//!
//! ```
//! use kestrel_core::seed::SeedStream;
//! use rand::Rng;
//!
//! let root = SeedStream::new(42);
//! let mut a = root.rng("actor-init");
//! let mut b = root.rng("actor-init");
//! assert_eq!(a.random::<u64>(), b.random::<u64>());
//! assert_ne!(root.seed("actor-init"), root.seed("critic-init"));
//! ```

use rand::SeedableRng;

/// The random number generator used across Kestrel: ChaCha8, whose output is fixed by
/// its seed on every platform (unlike `StdRng`, whose algorithm may change between
/// releases of `rand`).
pub type KRng = rand_chacha::ChaCha8Rng;

/// A root seed from which named, independent streams are split.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub struct SeedStream {
    root: u64,
}

impl SeedStream {
    /// A stream family rooted at `seed`.
    pub const fn new(seed: u64) -> Self {
        Self { root: seed }
    }

    /// The root seed.
    pub const fn root(&self) -> u64 {
        self.root
    }

    /// The seed of the stream called `name`.
    pub fn seed(&self, name: &str) -> u64 {
        splitmix64(self.root ^ splitmix64(fnv1a(name.as_bytes())))
    }

    /// A generator for the stream called `name`.
    pub fn rng(&self, name: &str) -> KRng {
        rng_from_seed(self.seed(name))
    }

    /// A child family, for a component that splits its own streams further.
    pub fn child(&self, name: &str) -> SeedStream {
        SeedStream::new(self.seed(name))
    }

    /// The `i`-th member of an indexed family (one per vector-env slot, one per run seed).
    pub fn index(&self, i: u64) -> SeedStream {
        SeedStream::new(splitmix64(
            self.root
                .wrapping_add(splitmix64(i ^ 0xA5A5_5A5A_DEAD_BEEF)),
        ))
    }
}

/// A generator seeded from a `u64` (expanded through SplitMix64 inside `rand`).
pub fn rng_from_seed(seed: u64) -> KRng {
    KRng::seed_from_u64(seed)
}

/// SplitMix64: a bijective 64-bit mixer (Steele, Lea and Flood 2014).
pub const fn splitmix64(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// FNV-1a, 64-bit: a stable hash of a stream name, and the hash that pairs a checkpoint's
/// parts with its envelope ([`crate::checkpoint`]). Not cryptographic.
pub const fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut i = 0;
    while i < bytes.len() {
        h ^= bytes[i] as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
        i += 1;
    }
    h
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    #[test]
    fn splitmix_matches_reference_values() {
        // Reference: the first outputs of the SplitMix64 generator seeded with 0
        // (state += golden gamma before mixing), from Vigna's splitmix64.c.
        assert_eq!(splitmix64(0), 0xE220_A839_7B1D_CDAF);
        assert_eq!(splitmix64(0x9E37_79B9_7F4A_7C15), 0x6E78_9E6A_A1B9_65F4);
    }

    #[test]
    fn fnv_matches_reference_values() {
        assert_eq!(fnv1a(b""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(fnv1a(b"a"), 0xaf63_dc4c_8601_ec8c);
    }

    #[test]
    fn streams_are_reproducible_and_distinct() {
        let s = SeedStream::new(7);
        let x: Vec<u64> = (0..4).map(|_| s.rng("x").random()).collect();
        assert!(x.windows(2).all(|w| w[0] == w[1]));
        let names = ["a", "b", "env", "actor", "critic"];
        let mut seeds: Vec<u64> = names.iter().map(|n| s.seed(n)).collect();
        seeds.extend((0..100).map(|i| s.index(i).root()));
        let n = seeds.len();
        seeds.sort_unstable();
        seeds.dedup();
        assert_eq!(seeds.len(), n);
    }

    #[test]
    fn different_roots_give_different_streams() {
        assert_ne!(
            SeedStream::new(1).seed("env"),
            SeedStream::new(2).seed("env")
        );
    }
}

//! Arbitrary bounds and values through `BoxSpace::new` and `Space::check_flat`:
//! bad bounds must give an error, never a panic, and a value accepted by the check
//! must be finite and within the bounds.
#![no_main]

use kestrel_core::{BoxSpace, Space};
use libfuzzer_sys::fuzz_target;

fn floats(bytes: &[u8]) -> Vec<f32> {
    bytes
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}

fuzz_target!(|data: &[u8]| {
    if data.len() < 2 {
        return;
    }
    let n = usize::from(data[0] % 8);
    let discrete = data[1] % 4 == 0;
    let vals = floats(&data[2..]);
    let (bounds, value) = vals.split_at(vals.len().min(2 * n));
    let low: Vec<f64> = bounds.iter().step_by(2).map(|&x| f64::from(x)).collect();
    let high: Vec<f64> = bounds.iter().skip(1).step_by(2).map(|&x| f64::from(x)).collect();
    let space = if discrete {
        Space::Discrete(n)
    } else {
        match BoxSpace::new(low, high, vec![n]) {
            Ok(b) => Space::Box(b),
            Err(_) => return,
        }
    };
    if space.check_flat(value).is_ok() {
        assert_eq!(value.len(), space.flat_dim());
        assert!(value.iter().all(|v| v.is_finite()));
        if let Space::Box(b) = &space {
            for (i, &v) in value.iter().enumerate() {
                assert!(f64::from(v) >= f64::from(b.low()[i] as f32));
                assert!(f64::from(v) <= f64::from(b.high()[i] as f32));
            }
        }
    }
});

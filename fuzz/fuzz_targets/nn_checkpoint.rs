//! Arbitrary bytes through `kestrel_nn::Checkpoint::from_bytes`, then into a small MLP and an
//! Adam state: a truncated, corrupt or mismatched checkpoint must give an error, never a panic,
//! and a successful restore must leave parameters of the model's own shapes.
#![no_main]

use kestrel_nn::{Activation, Adam, AdamConfig, Checkpoint, Parameters, Sequential};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(ck) = Checkpoint::from_bytes(data) else {
        return;
    };
    let Ok(mut net) = Sequential::mlp(&[3, 4, 2], Activation::Relu, None, 0) else {
        return;
    };
    let shapes: Vec<Vec<usize>> = net.params().iter().map(|p| p.value.shape().to_vec()).collect();
    let _ = ck.restore_params("", &mut net);
    let after: Vec<Vec<usize>> = net.params().iter().map(|p| p.value.shape().to_vec()).collect();
    assert_eq!(shapes, after);
    if let Ok(mut adam) = Adam::new(AdamConfig::default(), &net) {
        if ck.restore_adam("", &mut adam).is_ok() {
            let _ = adam.step(&mut net);
        }
    }
    // Whatever parsed must serialize again.
    let _ = ck.to_bytes();
});

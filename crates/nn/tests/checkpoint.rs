//! Save/load round trips, exact resume, and corrupt files.

use kestrel_nn::{
    Activation, Adam, AdamConfig, Checkpoint, MultiInputConfig, MultiInputNet, NnError, Parameters,
    Sequential, Tensor, loss,
};
use proptest::prelude::*;

fn train_steps(net: &mut Sequential, adam: &mut Adam, x: &Tensor, y: &Tensor, n: usize) {
    for _ in 0..n {
        let p = net.forward(x).unwrap();
        let l = loss::mse(&p, y).unwrap();
        net.zero_grad();
        net.backward_params(&l.grad).unwrap();
        adam.step(net).unwrap();
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(16))]

    #[test]
    fn save_load_bit_identical(sizes in prop::collection::vec(1usize..20, 2..5), seed in 0u64..1000) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("net.safetensors");
        let net = Sequential::mlp(&sizes, Activation::Relu, Some(Activation::Tanh), seed).unwrap();
        net.save(&path).unwrap();
        let mut other = Sequential::mlp(&sizes, Activation::Relu, Some(Activation::Tanh), seed + 1).unwrap();
        other.load(&path).unwrap();
        let a: Vec<u32> = net.flat_params().iter().map(|v| v.to_bits()).collect();
        let b: Vec<u32> = other.flat_params().iter().map(|v| v.to_bits()).collect();
        prop_assert_eq!(a, b);
        let x = Tensor::randn(&[5, sizes[0]], seed);
        let (mut n1, mut n2) = (net.clone(), other.clone());
        prop_assert_eq!(n1.predict(&x).unwrap(), n2.predict(&x).unwrap());
    }

    /// Any single corrupted byte, or any truncation, gives an error or a valid checkpoint; never
    /// a panic. Loading a corrupted checkpoint into a net either succeeds with the right shapes
    /// or errors.
    #[test]
    fn corrupt_bytes_never_panic(pos in 0usize..10_000, byte in any::<u8>(), cut in 0usize..10_000) {
        let net = Sequential::mlp(&[3, 5, 2], Activation::Relu, None, 0).unwrap();
        let mut ck = Checkpoint::new();
        ck.add_params("", &net).unwrap();
        let bytes = ck.to_bytes().unwrap();
        let mut bad = bytes.clone();
        let i = pos % bad.len();
        bad[i] = byte;
        let mut target = net.clone();
        if let Ok(c) = Checkpoint::from_bytes(&bad) {
            let _ = c.restore_params("", &mut target);
        }
        let cut = cut % bytes.len();
        prop_assert!(Checkpoint::from_bytes(&bytes[..cut]).is_err());
    }
}

#[test]
fn names_follow_torch_sequential() {
    let net = Sequential::mlp(
        &[36, 400, 300, 4],
        Activation::Relu,
        Some(Activation::Tanh),
        0,
    )
    .unwrap();
    let mut ck = Checkpoint::new();
    ck.add_params("", &net).unwrap();
    let names: Vec<&str> = ck.names().collect();
    assert_eq!(
        names,
        [
            "0.bias", "0.weight", "2.bias", "2.weight", "4.bias", "4.weight"
        ]
    );
    assert_eq!(ck.tensor("0.weight").unwrap().shape(), &[400, 36]);
    assert_eq!(ck.tensor("4.bias").unwrap().shape(), &[4]);
    assert_eq!(
        net.torch_repr(),
        "Sequential(\n  (0): Linear(36, 400)\n  (1): ReLU()\n  (2): Linear(400, 300)\n  (3): ReLU()\n  (4): Linear(300, 4)\n  (5): Tanh()\n)"
    );
}

#[test]
fn header_is_plain_safetensors() {
    let net = Sequential::mlp(&[2, 3], Activation::Relu, None, 0).unwrap();
    let mut ck = Checkpoint::new();
    ck.add_params("", &net).unwrap();
    let bytes = ck.to_bytes().unwrap();
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
    assert_eq!(header["0.weight"]["dtype"], "F32");
    assert_eq!(header["0.weight"]["shape"], serde_json::json!([3, 2]));
    // Data is little-endian f32, row-major [out, in].
    let off = header["0.weight"]["data_offsets"][0].as_u64().unwrap() as usize;
    let start = 8 + n + off;
    let w0 = f32::from_le_bytes(bytes[start..start + 4].try_into().unwrap());
    assert_eq!(w0, net.params()[0].value.data()[0]);
}

#[test]
fn resume_is_exact() {
    let x = Tensor::randn(&[16, 4], 1);
    let y = Tensor::randn(&[16, 2], 2);
    let cfg = AdamConfig {
        lr: 3e-3,
        weight_decay: 1e-4,
        ..AdamConfig::default()
    };
    let mut net = Sequential::mlp(&[4, 8, 2], Activation::Tanh, None, 3).unwrap();
    let mut adam = Adam::new(cfg, &net).unwrap();
    train_steps(&mut net, &mut adam, &x, &y, 5);

    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("ck.safetensors");
    let mut ck = Checkpoint::new();
    ck.add_params("net.", &net).unwrap();
    ck.add_adam("opt.", &adam).unwrap();
    ck.set_metadata("step", "5");
    ck.save(&path).unwrap();

    // Continue the original.
    train_steps(&mut net, &mut adam, &x, &y, 5);

    // Resume into fresh objects with a different seed and lr.
    let mut net2 = Sequential::mlp(&[4, 8, 2], Activation::Tanh, None, 99).unwrap();
    let mut adam2 = Adam::new(AdamConfig::with_lr(0.1), &net2).unwrap();
    let ck2 = Checkpoint::load(&path).unwrap();
    assert_eq!(ck2.metadata("step"), Some("5"));
    ck2.restore_params("net.", &mut net2).unwrap();
    ck2.restore_adam("opt.", &mut adam2).unwrap();
    assert_eq!(adam2.steps(), 5);
    assert_eq!(adam2.config(), &cfg);
    train_steps(&mut net2, &mut adam2, &x, &y, 5);
    assert_eq!(net.flat_params(), net2.flat_params());
    assert_eq!(adam, adam2);
}

#[test]
fn mismatches_name_the_tensor_and_shapes() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("a.safetensors");
    let net = Sequential::mlp(&[3, 5, 2], Activation::Relu, None, 0).unwrap();
    net.save(&path).unwrap();

    let mut wider = Sequential::mlp(&[3, 6, 2], Activation::Relu, None, 0).unwrap();
    let before = wider.clone();
    let err = wider.load(&path).unwrap_err();
    match &err {
        NnError::TensorShape {
            name,
            expected,
            found,
        } => {
            assert_eq!(name, "0.weight");
            assert_eq!(expected, &[6, 3]);
            assert_eq!(found, &[5, 3]);
        }
        e => panic!("unexpected error {e}"),
    }
    assert!(err.to_string().contains("0.weight"));
    assert_eq!(wider, before, "a failed load changes nothing");

    let mut deeper = Sequential::mlp(&[3, 5, 5, 2], Activation::Relu, None, 0).unwrap();
    let err = deeper.load(&path).unwrap_err();
    assert!(
        matches!(
            err,
            NnError::TensorShape { .. } | NnError::MissingTensor { .. }
        ),
        "{err}"
    );

    let mut deeper2 = Sequential::mlp(&[3, 5, 2, 2], Activation::Relu, None, 0).unwrap();
    let err = deeper2.load(&path).unwrap_err();
    assert!(
        matches!(&err, NnError::MissingTensor { name } if name == "4.weight"),
        "{err}"
    );

    // Truncated file on disk.
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() - 3]).unwrap();
    let mut n = net.clone();
    assert!(matches!(
        n.load(&path).unwrap_err(),
        NnError::CorruptCheckpoint(_)
    ));
    // Missing file.
    assert!(matches!(
        n.load(dir.path().join("none")).unwrap_err(),
        NnError::Io { .. }
    ));
    // Garbage.
    assert!(Checkpoint::from_bytes(b"not a checkpoint at all").is_err());
    assert!(Checkpoint::from_bytes(&[]).is_err());
}

#[test]
fn multi_input_round_trip_and_atomic_write() {
    let cfg = MultiInputConfig {
        image: (1, 36, 36),
        vector_dim: 4,
        ..MultiInputConfig::default()
    };
    let net = MultiInputNet::new(&cfg, 1).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("m.safetensors");
    net.save(&path).unwrap();
    net.save(&path).unwrap(); // overwrite in place
    let leftovers: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
    assert_eq!(leftovers.len(), 1, "no temporary file left behind");
    let mut other = MultiInputNet::new(&cfg, 2).unwrap();
    other.load(&path).unwrap();
    assert_eq!(net.flat_params(), other.flat_params());
    let ck = Checkpoint::load(&path).unwrap();
    assert_eq!(ck.tensor("cnn.0.weight").unwrap().shape(), &[32, 1, 8, 8]);
    assert_eq!(ck.tensor("cnn.7.weight").unwrap().shape(), &[256, 64]);
    assert_eq!(ck.tensor("vector.0.weight").unwrap().shape(), &[16, 4]);
    assert_eq!(ck.tensor("head.0.weight").unwrap().shape(), &[6, 272]);
}

//! Supervised learning: the multi-input net (Nature CNN + vector branch) learns a synthetic task.

use kestrel_nn::{Adam, AdamConfig, MultiInputConfig, MultiInputNet, Parameters, Tensor, loss};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const S: usize = 36;

/// Class = 2 * (bar is vertical) + (vector[0] > 0). The image alone or the vector alone gives at
/// most 50%: the net must use both inputs.
fn dataset(n: usize, seed: u64) -> (Vec<f32>, Vec<f32>, Vec<usize>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut imgs = vec![0.0f32; n * S * S];
    let mut vecs = vec![0.0f32; n * 3];
    let mut labels = Vec::with_capacity(n);
    for k in 0..n {
        let img = &mut imgs[k * S * S..(k + 1) * S * S];
        for p in img.iter_mut() {
            *p = rng.random_range(0.0..0.2);
        }
        let vertical = rng.random_bool(0.5);
        let len = rng.random_range(14..26);
        let (a, b) = (rng.random_range(0..S - len), rng.random_range(0..S - 3));
        for i in 0..len {
            for t in 0..3 {
                let (y, x) = if vertical {
                    (a + i, b + t)
                } else {
                    (b + t, a + i)
                };
                img[y * S + x] = 1.0;
            }
        }
        let positive = rng.random_bool(0.5);
        let mag: f32 = rng.random_range(0.2..1.0);
        vecs[k * 3] = if positive { mag } else { -mag };
        vecs[k * 3 + 1] = rng.random_range(-1.0..1.0);
        vecs[k * 3 + 2] = rng.random_range(-1.0..1.0);
        labels.push(2 * usize::from(vertical) + usize::from(positive));
    }
    (imgs, vecs, labels)
}

#[test]
fn multi_input_net_learns_synthetic_images() {
    let cfg = MultiInputConfig {
        image: (1, S, S),
        vector_dim: 3,
        vector_hidden: 16,
        head_hidden: vec![],
        outputs: 4,
    };
    let mut net = MultiInputNet::new(&cfg, 7).unwrap();
    let mut adam = Adam::new(AdamConfig::with_lr(1e-3), &net).unwrap();
    let (n_train, n_test, batch) = (768, 256, 32);
    let (imgs, vecs, labels) = dataset(n_train, 1);
    let mut order: Vec<usize> = (0..n_train).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    for _epoch in 0..8 {
        for i in (1..n_train).rev() {
            order.swap(i, rng.random_range(0..=i));
        }
        for chunk in order.chunks(batch) {
            let mut bi = Vec::with_capacity(chunk.len() * S * S);
            let mut bv = Vec::with_capacity(chunk.len() * 3);
            let mut bl = Vec::with_capacity(chunk.len());
            for &k in chunk {
                bi.extend_from_slice(&imgs[k * S * S..(k + 1) * S * S]);
                bv.extend_from_slice(&vecs[k * 3..(k + 1) * 3]);
                bl.push(labels[k]);
            }
            let img = Tensor::from_vec(&[chunk.len(), 1, S, S], bi).unwrap();
            let v = Tensor::from_vec(&[chunk.len(), 3], bv).unwrap();
            let logits = net.forward(&img, &v).unwrap();
            let l = loss::softmax_cross_entropy(&logits, &bl).unwrap();
            net.zero_grad();
            net.backward_params(&l.grad).unwrap();
            adam.step(&mut net).unwrap();
        }
    }
    let (imgs, vecs, labels) = dataset(n_test, 3);
    let img = Tensor::from_vec(&[n_test, 1, S, S], imgs).unwrap();
    let v = Tensor::from_vec(&[n_test, 3], vecs).unwrap();
    let pred = net.predict(&img, &v).unwrap().argmax_rows();
    let correct = pred.iter().zip(&labels).filter(|(a, b)| a == b).count();
    let acc = correct as f64 / n_test as f64;
    assert!(acc > 0.95, "test accuracy {acc}");
}

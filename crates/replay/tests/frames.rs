//! `FrameReplay` against the `f32` layout it replaces: the same transitions pushed into a
//! [`Uniform`] buffer and sampled with the same RNG give the same rows, the frames within
//! [`QUANT_ERROR_BOUND`] and everything else exactly; the frames it keeps are exactly the
//! distinct frames of the live transitions; dumps round-trip and corrupt ones are errors.

use kestrel_replay::{
    Batch, FrameLayout, FrameReplay, NStep, QUANT_ERROR_BOUND, ReplayConfig, ReplayError,
    Transition, Uniform,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A stream of observations shaped like `corridor-dynamic`'s: `stack` frames taken at the
/// start, middle and end of each action, the start frame being the end frame of the action
/// before; at reset every frame is the reset frame. Frames are random levels plus random
/// off-level values, so any two frames differ.
struct Stream {
    layout: FrameLayout,
    rng: ChaCha8Rng,
    obs: Vec<f32>,
    t: usize,
}

impl Stream {
    fn new(layout: FrameLayout, seed: u64) -> Self {
        let mut s = Self {
            layout,
            rng: ChaCha8Rng::seed_from_u64(seed),
            obs: Vec::new(),
            t: 0,
        };
        s.reset();
        s
    }

    fn frame(&mut self) -> Vec<f32> {
        (0..self.layout.frame_len())
            .map(|_| self.rng.random_range(0.0..=1.0f32))
            .collect()
    }

    fn vector(&mut self) -> Vec<f32> {
        (0..self.layout.vector_dim)
            .map(|_| self.rng.random_range(-5.0..5.0f32))
            .collect()
    }

    fn reset(&mut self) {
        let f = self.frame();
        let v = self.vector();
        self.obs = [vec![f; self.layout.frames].concat(), v].concat();
        self.t = 0;
    }

    /// The next observation, and whether the step ends the episode (terminated, truncated).
    fn step(&mut self) -> (Vec<f32>, bool, bool) {
        let fl = self.layout.frame_len();
        let n = self.layout.frames;
        let last = self.obs[(n - 1) * fl..n * fl].to_vec();
        let mut frames = vec![last];
        for _ in 1..n {
            frames.push(self.frame());
        }
        // A single-frame stream renders one new frame per step.
        if n == 1 {
            frames[0] = self.frame();
        }
        let v = self.vector();
        self.t += 1;
        let terminated = self.rng.random_bool(0.08);
        let truncated = !terminated && self.t == 20;
        ([frames.concat(), v].concat(), terminated, truncated)
    }
}

fn assert_rows_match(layout: &FrameLayout, got: &Batch, want: &Batch) {
    assert_eq!(got.indices(), want.indices());
    assert_eq!(got.rewards(), want.rewards());
    assert_eq!(got.discounts(), want.discounts());
    assert_eq!(got.terminated(), want.terminated());
    assert_eq!(got.n_steps(), want.n_steps());
    assert_eq!(got.actions(), want.actions());
    let il = layout.image_len();
    for i in 0..got.len() {
        for (g, w) in [
            (got.obs_row(i), want.obs_row(i)),
            (got.next_obs_row(i), want.next_obs_row(i)),
        ] {
            for (k, (a, b)) in g[..il].iter().zip(&w[..il]).enumerate() {
                assert!(
                    (a - b).abs() <= QUANT_ERROR_BOUND,
                    "row {i} pixel {k}: {a} vs {b}"
                );
            }
            assert_eq!(&g[il..], &w[il..], "row {i}: the vector part is exact");
        }
    }
}

/// The distinct frames (as 8-bit levels) of the transitions stored in `reference`.
fn distinct_frames(layout: &FrameLayout, reference: &Uniform) -> usize {
    let fl = layout.frame_len();
    let mut seen = std::collections::HashSet::new();
    for slot in 0..reference.len() {
        let t = reference.storage().get(slot).unwrap().transition;
        for obs in [t.obs, t.next_obs] {
            for k in 0..layout.frames {
                let q: Vec<u8> = obs[k * fl..(k + 1) * fl]
                    .iter()
                    .map(|&x| kestrel_replay::frames::quantize(x))
                    .collect();
                seen.insert(q);
            }
        }
    }
    seen.len()
}

fn run(layout: FrameLayout, capacity: usize, pushes: usize, nstep: NStep, seed: u64) {
    let mut frames = FrameReplay::new(capacity, layout, 2)
        .unwrap()
        .with_n_step(nstep);
    let cfg = ReplayConfig::new(capacity, layout.obs_dim(), 2);
    let mut reference = Uniform::new(cfg).unwrap().with_n_step(nstep);
    let mut stream = Stream::new(layout, seed);
    let mut rng_a = ChaCha8Rng::seed_from_u64(seed + 1);
    let mut rng_b = ChaCha8Rng::seed_from_u64(seed + 1);
    let mut got = Batch::new(16, layout.obs_dim(), 2);
    let mut want = Batch::for_config(&cfg, 16);
    for p in 0..pushes {
        let obs = stream.obs.clone();
        let (next, terminated, truncated) = stream.step();
        let action = [p as f32, -1.0];
        let t = Transition::new(
            &obs,
            &action,
            p as f32 * 0.25 - 3.0,
            &next,
            terminated,
            truncated,
        );
        assert_eq!(frames.push(&t).unwrap(), reference.push(&t).unwrap());
        if terminated || truncated {
            stream.reset();
        } else {
            stream.obs = next;
        }
        if p % 7 == 3 {
            frames.sample_into(&mut got, &mut rng_a).unwrap();
            reference.sample_into(&mut want, &mut rng_b).unwrap();
            assert_rows_match(&layout, &got, &want);
        }
        if p % 23 == 0 {
            assert_eq!(
                frames.frames_stored(),
                distinct_frames(&layout, &reference),
                "push {p}: each distinct frame is stored once, and no other"
            );
        }
    }
    assert_eq!(frames.len(), reference.len());
}

#[test]
fn static_frames_match_the_f32_layout() {
    run(FrameLayout::new(1, 5, 7, 4), 40, 300, NStep::default(), 1);
}

#[test]
fn stacked_frames_match_the_f32_layout_with_n_step_targets() {
    run(
        FrameLayout::new(3, 6, 4, 3),
        50,
        400,
        NStep::new(3, 0.9).unwrap(),
        2,
    );
}

#[test]
fn capacity_one_and_no_vector_part() {
    run(FrameLayout::new(2, 3, 3, 0), 1, 60, NStep::default(), 3);
}

/// A static stream stores one frame per step plus one per episode start; the dynamic one
/// two per step plus one per episode start (the issue's ~2.3 GB for 50k transitions of
/// 3 × 150 × 150 is this count times 22 500 bytes).
#[test]
fn frames_per_transition() {
    for (frames, per_step) in [(1usize, 1usize), (3, 2)] {
        let layout = FrameLayout::new(frames, 32, 32, 2);
        let mut buf = FrameReplay::new(1_000, layout, 1).unwrap();
        let mut s = Stream::new(layout, 9);
        let mut episodes = 1;
        for _ in 0..1_000 {
            let obs = s.obs.clone();
            let (next, term, trunc) = s.step();
            buf.push(&Transition::new(&obs, &[0.0], 0.0, &next, term, trunc))
                .unwrap();
            if term || trunc {
                s.reset();
                episodes += 1;
            } else {
                s.obs = next;
            }
        }
        // Each episode's reset frame, then `per_step` new frames per step (the last
        // episode's reset frame may not have been pushed yet).
        let stored = buf.frames_stored();
        assert!(
            stored == 1_000 * per_step + episodes || stored == 1_000 * per_step + episodes - 1,
            "{frames} frames: {stored} stored, {episodes} episodes"
        );
        // Against the f32 layout's 2 · frames · 1024 · 4 bytes of image per transition:
        // 1 or 2 bytes per pixel of one frame, plus the vector records.
        let f32_bytes = 1_000 * 2 * layout.image_len() * 4;
        assert!(buf.memory_bytes() * 6 < f32_bytes, "{}", buf.memory_bytes());
    }
}

#[test]
fn bad_input_is_an_error_and_changes_nothing() {
    let layout = FrameLayout::new(1, 2, 2, 1);
    let mut buf = FrameReplay::new(4, layout, 1).unwrap();
    let good = [0.5f32, 0.5, 0.5, 0.5, 7.0];
    buf.push(&Transition::new(&good, &[0.0], 1.0, &good, false, false))
        .unwrap();
    let before = buf.clone();
    let far = [0.5f32, 0.5, 20.0, 0.5, 7.0];
    match buf.push(&Transition::new(&good, &[0.0], 1.0, &far, false, false)) {
        Err(ReplayError::PixelOutOfRange {
            field: "next_obs",
            index: 2,
            value,
        }) => assert_eq!(value, 20.0),
        other => panic!("{other:?}"),
    }
    let nan = [0.5f32, f32::NAN, 0.5, 0.5, 7.0];
    assert!(matches!(
        buf.push(&Transition::new(&nan, &[0.0], 1.0, &good, false, false)),
        Err(ReplayError::NonFinite {
            field: "obs",
            index: 1,
            ..
        })
    ));
    assert!(matches!(
        buf.push(&Transition::new(
            &good[..4],
            &[0.0],
            1.0,
            &good,
            false,
            false
        )),
        Err(ReplayError::Length { .. })
    ));
    assert_eq!(buf, before);
    assert_eq!(buf.frames_stored(), 1);
    assert!(FrameReplay::new(4, FrameLayout::new(0, 2, 2, 1), 1).is_err());
    assert!(FrameReplay::new(4, FrameLayout::new(1, 0, 2, 1), 1).is_err());
    assert!(FrameReplay::new(0, layout, 1).is_err());
    let mut empty = FrameReplay::new(4, layout, 1).unwrap();
    let mut b = Batch::new(2, 5, 1);
    assert!(matches!(
        empty.sample_into(&mut b, &mut ChaCha8Rng::seed_from_u64(0)),
        Err(ReplayError::Empty)
    ));
}

#[test]
fn dumps_round_trip_and_resume_exactly() {
    let layout = FrameLayout::new(3, 4, 4, 2);
    let mut buf = FrameReplay::new(30, layout, 1)
        .unwrap()
        .with_n_step(NStep::new(2, 0.95).unwrap());
    let mut s = Stream::new(layout, 5);
    let push = |buf: &mut FrameReplay, s: &mut Stream, p: usize| {
        let obs = s.obs.clone();
        let (next, term, trunc) = s.step();
        buf.push(&Transition::new(&obs, &[p as f32], 1.0, &next, term, trunc))
            .unwrap();
        if term || trunc {
            s.reset();
        } else {
            s.obs = next;
        }
    };
    for p in 0..75 {
        push(&mut buf, &mut s, p);
    }
    let bytes = buf.to_bytes();
    let mut back = FrameReplay::from_bytes(&bytes).unwrap();
    assert_eq!(back, buf);
    let mut s2 = Stream {
        layout,
        rng: s.rng.clone(),
        obs: s.obs.clone(),
        t: s.t,
    };
    for p in 75..120 {
        push(&mut buf, &mut s, p);
        push(&mut back, &mut s2, p);
    }
    assert_eq!(back, buf);
    let (mut a, mut b) = (
        Batch::new(8, layout.obs_dim(), 1),
        Batch::new(8, layout.obs_dim(), 1),
    );
    buf.sample_into(&mut a, &mut ChaCha8Rng::seed_from_u64(4))
        .unwrap();
    back.sample_into(&mut b, &mut ChaCha8Rng::seed_from_u64(4))
        .unwrap();
    assert_eq!(a, b);

    // Every truncation and every single flipped byte is an error, never a panic.
    for cut in [0, 10, bytes.len() / 2, bytes.len() - 1] {
        assert!(
            FrameReplay::from_bytes(&bytes[..cut]).is_err(),
            "cut at {cut}"
        );
    }
    for at in (0..bytes.len()).step_by(97) {
        let mut bad = bytes.clone();
        bad[at] ^= 0x10;
        assert!(FrameReplay::from_bytes(&bad).is_err(), "flip at {at}");
    }
    // Another buffer kind's dump is refused.
    let u = Uniform::new(ReplayConfig::new(4, 2, 1)).unwrap();
    assert!(FrameReplay::from_bytes(&u.to_bytes()).is_err());
}

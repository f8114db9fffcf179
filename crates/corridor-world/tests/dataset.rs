//! The collision dataset: labelling, round trip, truncation errors.

use kestrel_corridor::dataset::{CollisionDataset, generate_static};
use kestrel_corridor::{CorridorConfig, CorridorStatic};

#[test]
fn generated_labels_are_the_last_k_frames_before_each_collision() {
    let mut env = CorridorStatic::new(
        CorridorConfig::default()
            .with_resolution(6, 6)
            .with_max_steps(120),
    )
    .unwrap();
    let (data, report) = generate_static(&mut env, 12, 3, 0.7, 9).unwrap();
    assert_eq!(report.episodes, 12);
    assert!(report.collisions > 0, "{report:?}");
    assert_eq!(data.sample_len(), 36);
    assert_eq!(data.frames.len(), data.len() * 36);
    let positives: usize = data.labels.iter().map(|&l| usize::from(l)).sum();
    assert_eq!(positives, report.positives);
    // Exactly k = 3 per collision: columns are at least 14 m from the start box, so every
    // collision episode has many more than 3 frames.
    assert_eq!(positives, 3 * report.collisions);
    // The last sample of the dataset ends an episode; positives come in runs of 3.
    let runs = data
        .labels
        .windows(2)
        .filter(|w| w[0] == 0 && w[1] == 1)
        .count()
        + usize::from(data.labels[0] == 1);
    assert_eq!(runs, report.collisions);
    // Same seed, same dataset.
    let (again, _) = generate_static(&mut env, 12, 3, 0.7, 9).unwrap();
    assert_eq!(data, again);
}

#[test]
fn round_trip_and_truncation() {
    let mut d = CollisionDataset::new(2, 2, 1);
    d.push(&[0.0, 0.5, 1.0, 0.25], false).unwrap();
    d.push(&[1.0, 1.0, 0.0, 0.0], true).unwrap();
    assert!(d.push(&[0.0; 3], true).is_err());
    assert_eq!(d.sample(0).unwrap(), (&[0u8, 128, 255, 64][..], 0));
    let mut bytes = vec![];
    d.write(&mut bytes).unwrap();
    assert_eq!(bytes.len(), 28 + 2 * 5);
    assert_eq!(CollisionDataset::from_bytes(&bytes).unwrap(), d);
    for cut in 0..bytes.len() {
        let e = CollisionDataset::from_bytes(&bytes[..cut]).unwrap_err();
        assert!(e.to_string().contains("bytes"), "{e}");
    }
    let mut longer = bytes.clone();
    longer.push(0);
    assert!(CollisionDataset::from_bytes(&longer).is_err());
    let mut bad = bytes.clone();
    bad[0] = b'X';
    assert!(
        CollisionDataset::from_bytes(&bad)
            .unwrap_err()
            .to_string()
            .contains("magic")
    );
    let mut bad_label = bytes.clone();
    bad_label[28] = 7;
    assert!(CollisionDataset::from_bytes(&bad_label).is_err());
    // Files and manifest.
    let dir = std::env::temp_dir().join(format!("kcds-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let report = kestrel_corridor::dataset::GenerationReport {
        episodes: 1,
        collisions: 1,
        positives: 1,
    };
    d.write_files(&dir, "tiny", 3, &report, 5).unwrap();
    let back = CollisionDataset::read(std::fs::File::open(dir.join("tiny.kcds")).unwrap()).unwrap();
    assert_eq!(back, d);
    let manifest = std::fs::read_to_string(dir.join("tiny.manifest.toml")).unwrap();
    assert!(manifest.contains("samples = 2") && manifest.contains("k = 3"));
    std::fs::remove_dir_all(&dir).unwrap();
}

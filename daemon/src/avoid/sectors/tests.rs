use super::*;

const P: SectorParams = SectorParams {
    min_cm: 30,
    max_cm: 2000,
    inflation_m: 0.65,
    stale_after_s: 0.3,
};

fn ob(bearing_deg: f32, range_m: f32, half_width_deg: f32) -> SectorObstacle {
    SectorObstacle {
        bearing_deg,
        range_m,
        half_width_deg,
    }
}

/// Bins that differ from the clear value, as (bin, cm).
fn painted(m: &SectorMap) -> Vec<(usize, u16)> {
    m.0.iter()
        .copied()
        .enumerate()
        .filter(|&(_, d)| d != 2001)
        .collect()
}

#[test]
fn empty_and_seen_is_max_plus_one() {
    let m = P.build([], BinMask::ALL, Some(0.0));
    assert!(m.0.iter().all(|&d| d == 2001));
}

#[test]
fn obstacle_straddling_zero() {
    // half = 2 + atan(0.65 / 10) = 5.72°, reach 8.22°: offsets 0 and ±5 hit.
    let m = P.build([ob(0.0, 10.0, 2.0)], BinMask::ALL, Some(0.0));
    assert_eq!(painted(&m), vec![(0, 1000), (1, 1000), (71, 1000)]);
}

#[test]
fn obstacle_just_left_of_zero() {
    // half = 1 + atan(0.65 / 5) = 8.41°, reach 10.91° around 357°:
    // bins 70 (−7), 71 (−2), 0 (+3), 1 (+8) hit; 69 (−12) and 2 (+13) do not.
    let m = P.build([ob(357.0, 5.0, 1.0)], BinMask::ALL, Some(0.0));
    assert_eq!(painted(&m), vec![(0, 500), (1, 500), (70, 500), (71, 500)]);
}

#[test]
fn overlapping_obstacles_keep_the_minimum() {
    let m = P.build(
        [ob(40.0, 8.0, 2.0), ob(50.0, 4.0, 0.0)],
        BinMask::ALL,
        Some(0.1),
    );
    // 40°/8 m: half 6.64 → bins 7, 8, 9. 50°/4 m: half 9.23 → bins 8..=12.
    assert_eq!(
        painted(&m),
        vec![
            (7, 800),
            (8, 400),
            (9, 400),
            (10, 400),
            (11, 400),
            (12, 400)
        ]
    );
}

#[test]
fn bin_edges_follow_the_half_open_intervals() {
    let p = SectorParams {
        inflation_m: 0.0,
        ..P
    };
    // 2.5° belongs to bin 1, not bin 0.
    assert_eq!(
        painted(&p.build([ob(2.5, 3.0, 0.0)], BinMask::ALL, Some(0.0))),
        vec![(1, 300)]
    );
    assert_eq!(
        painted(&p.build([ob(2.49, 3.0, 0.0)], BinMask::ALL, Some(0.0))),
        vec![(0, 300)]
    );
    // An obstacle whose right edge sits exactly on 7.5° reaches bin 2.
    assert_eq!(
        painted(&p.build([ob(5.0, 3.0, 2.5)], BinMask::ALL, Some(0.0))),
        vec![(1, 300), (2, 300)]
    );
}

#[test]
fn distances_clamp_to_min_and_max() {
    let m = P.build([ob(180.0, 50.0, 0.0)], BinMask::ALL, Some(0.0));
    assert_eq!(m.0[36], 2000);
    let m = P.build([ob(180.0, 0.1, 0.0)], BinMask::ALL, Some(0.0));
    // atan(0.65 / 0.1) = 81.3°: the near half of the ring is blocked at min.
    assert_eq!(m.0[36], 30);
    assert_eq!(m.0[36 - 16], 30);
    assert_eq!(m.0[36 - 18], 2001);
}

#[test]
fn unseen_bins_stay_unknown_even_with_obstacles() {
    let mut seen = BinMask::ALL;
    seen = seen.difference({
        let mut m = BinMask::EMPTY;
        m.insert(8);
        m
    });
    let m = P.build([ob(40.0, 8.0, 2.0)], seen, Some(0.0));
    assert_eq!(
        (m.0[7], m.0[8], m.0[9], m.0[10]),
        (800, u16::MAX, 800, 2001)
    );
}

#[test]
fn stale_or_missing_frames_are_all_unknown() {
    assert_eq!(P.build([], BinMask::ALL, Some(0.31)), SectorMap::UNKNOWN);
    assert_eq!(P.build([], BinMask::ALL, None), SectorMap::UNKNOWN);
    assert_eq!(
        P.build([], BinMask::ALL, Some(f32::NAN)),
        SectorMap::UNKNOWN
    );
    assert_eq!(P.build([], BinMask::ALL, Some(0.3)).0[0], 2001);
}

#[test]
fn non_finite_obstacles_are_ignored() {
    let m = P.build(
        [ob(f32::NAN, 5.0, 1.0), ob(10.0, f32::INFINITY, 1.0)],
        BinMask::ALL,
        Some(0.0),
    );
    assert!(painted(&m).is_empty());
}

//! `iou_raster_corners` against pixel counts produced by scikit-image itself
//! (`skimage.draw.polygon`, as GG-CNN uses it); see `data/gen_skimage_fixture.py`.

use grasp_geom::iou_raster_corners;

#[test]
fn raster_iou_matches_skimage_bit_for_bit() {
    let text = include_str!("data/skimage_raster.txt");
    let mut n = 0;
    for (lineno, line) in text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.starts_with('#'))
    {
        let f: Vec<&str> = line.split_whitespace().collect();
        assert_eq!(f.len(), 20, "line {}", lineno + 1);
        let shape = (f[0] != "-").then(|| (f[0].parse().unwrap(), f[1].parse().unwrap()));
        let v: Vec<f64> = f[2..18].iter().map(|s| s.parse().unwrap()).collect();
        let quad = |o: usize| std::array::from_fn(|k| [v[o + 2 * k], v[o + 2 * k + 1]]);
        let (a, b): ([[f64; 2]; 4], [[f64; 2]; 4]) = (quad(0), quad(8));
        let inter: u64 = f[18].parse().unwrap();
        let union: u64 = f[19].parse().unwrap();
        let want = if union == 0 {
            0.0
        } else {
            inter as f64 / union as f64
        };
        assert_eq!(
            iou_raster_corners(&a, &b, shape),
            want,
            "line {}: {line}",
            lineno + 1
        );
        assert_eq!(
            iou_raster_corners(&b, &a, shape),
            want,
            "line {} swapped",
            lineno + 1
        );
        n += 1;
    }
    assert_eq!(n, 350);
}

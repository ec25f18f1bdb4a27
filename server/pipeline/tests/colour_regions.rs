//! Colour regions, the pointer's way of narrowing a search to a colour a label names and of
//! telling apart two things of it: on drawn shapes whose counts and centroids are known exactly.

use crossinstruct_pipeline::imaging::Rgb;
use crossinstruct_pipeline::pointing::colour::{ColourRegions, colour_range};
use crossinstruct_pipeline::pointing::exemplar::Prepared;

const YELLOW: [u8; 3] = [230, 200, 20];
const WOOD: [u8; 3] = [170, 110, 60];

fn fill(img: &mut Rgb, x0: usize, y0: usize, w: usize, h: usize, c: [u8; 3]) {
    for y in y0..y0 + h {
        for x in x0..x0 + w {
            img.blend(x as i64, y as i64, c, 1.0);
        }
    }
}

/// A wood-coloured image with a tall yellow "cup" (12 × 30 px) and a wide yellow "plate"
/// (50 × 20 px), apart.
fn cup_and_plate() -> ColourRegions {
    let mut img = Rgb::new(200, 120);
    fill(&mut img, 0, 0, 200, 120, WOOD);
    fill(&mut img, 20, 40, 12, 30, YELLOW);
    fill(&mut img, 100, 60, 50, 20, YELLOW);
    let range = colour_range("yellow").expect("yellow is a known colour");
    ColourRegions::new(&Prepared::new(&img, 1), &range)
}

#[test]
fn each_thing_of_the_colour_is_one_region_with_its_exact_size_and_centroid() {
    let regions = cup_and_plate();
    let found: Vec<(u32, usize, [f64; 2])> = regions.regions(1).collect();
    assert_eq!(found.len(), 2, "{found:?}");
    // Centroids of pixel centres: the middle of each rectangle (x0 + (w − 1)/2).
    let cup = found
        .iter()
        .find(|r| r.1 == 12 * 30)
        .expect("the cup, 360 px");
    let plate = found
        .iter()
        .find(|r| r.1 == 50 * 20)
        .expect("the plate, 1000 px");
    for (r, centre) in [(cup, [25.5, 54.5]), (plate, [124.5, 69.5])] {
        let c = regions.centre(r.0).expect("centre");
        assert!(
            (c[0] - centre[0]).abs() < 1e-9 && (c[1] - centre[1]).abs() < 1e-9,
            "{c:?}"
        );
        assert_eq!(regions.size(r.0), r.1);
    }
    // Specks below the size asked for are left out.
    assert_eq!(regions.regions(361).count(), 1);
}

#[test]
fn a_point_just_off_a_region_is_on_it_within_reach_and_not_beyond() {
    let regions = cup_and_plate();
    let plate = regions.region_near([120.0, 70.0], 0.0);
    assert!(plate.is_some());
    // 4 px above the plate's top row (y = 60).
    assert_eq!(regions.region_near([120.0, 56.0], 0.0), None);
    assert_eq!(regions.region_near([120.0, 56.0], 5.0), plate);
    assert_eq!(regions.region_near([120.0, 56.0], 3.0), None);
    assert!(regions.any_within([120.0, 56.0], 4.0));
    assert!(!regions.any_within([120.0, 56.0], 3.0));
    // The nearer of two regions wins; off the image is nowhere.
    let cup = regions.region_near([25.0, 50.0], 0.0);
    assert_eq!(regions.region_near([36.0, 50.0], 100.0), cup);
    assert_eq!(regions.region_near([-50.0, -50.0], 10.0), None);
    assert_eq!(regions.region_near([500.0, 10.0], 0.0), None);
}

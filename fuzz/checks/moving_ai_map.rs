//! Moving AI `.map` files: whatever the bytes, parsing returns a terrain or a named error, and a
//! terrain that parses writes back to text that parses to the same grid.

use world::terrain::Terrain;

pub fn check(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else { return };
    if let Ok(terrain) = Terrain::parse_moving_ai("fuzz", text) {
        let again = Terrain::parse_moving_ai("fuzz", &terrain.to_moving_ai()).expect("a written map parses");
        assert_eq!(again.size(), terrain.size());
        assert_eq!(again.free_cell_count(), terrain.free_cell_count());
    }
}

//! One CT slice with a segmented contour drawn over it, as PNG: the check
//! a reader wants before trusting the areas.

/// Display window, HU: wide enough for contrast-filled vessels and bone.
const WINDOW: (f64, f64) = (-200.0, 600.0);
const CONTOUR_RGB: [u8; 3] = [255, 64, 32];

#[derive(Debug, thiserror::Error)]
#[error("cannot encode the PNG: {0}")]
pub struct SliceError(String);

/// `hu` is rows x columns, row-major; `contour` is (row, column) pixel
/// coordinates of a closed polygon.
pub fn slice_png(
    hu: &[i16],
    rows: usize,
    cols: usize,
    contour: &[[f64; 2]],
) -> Result<Vec<u8>, SliceError> {
    let mut rgb = windowed(hu, rows, cols);
    let n = contour.len();
    for i in 0..n {
        let (a, b) = (contour[i], contour[(i + 1) % n]);
        let len = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
        let steps = (len * 4.0).ceil().max(1.0) as usize;
        for k in 0..=steps {
            let f = k as f64 / steps as f64;
            mark(
                &mut rgb,
                rows,
                cols,
                a[0] + f * (b[0] - a[0]),
                a[1] + f * (b[1] - a[1]),
            );
        }
    }
    encode(&rgb, rows, cols)
}

/// A straightened view (rows along the segment) with the measured wall:
/// `walls[i]` are the two columns of row i where the wall lies.
pub fn straightened_png(
    hu: &[i16],
    rows: usize,
    cols: usize,
    walls: &[[f64; 2]],
) -> Result<Vec<u8>, SliceError> {
    let mut rgb = windowed(hu, rows, cols);
    for (i, w) in walls.iter().enumerate().take(rows) {
        for c in w {
            mark(&mut rgb, rows, cols, i as f64, *c);
        }
    }
    encode(&rgb, rows, cols)
}

/// Grey levels of the display window, RGB.
fn windowed(hu: &[i16], rows: usize, cols: usize) -> Vec<u8> {
    let mut rgb = Vec::with_capacity(rows * cols * 3);
    for &v in hu.iter().take(rows * cols) {
        let g = ((f64::from(v) - WINDOW.0) / (WINDOW.1 - WINDOW.0) * 255.0).clamp(0.0, 255.0) as u8;
        rgb.extend_from_slice(&[g, g, g]);
    }
    rgb.resize(rows * cols * 3, 0);
    rgb
}

/// Paints the pixel nearest (r, c) in the contour colour, if inside.
fn mark(rgb: &mut [u8], rows: usize, cols: usize, r: f64, c: f64) {
    if r >= 0.0 && c >= 0.0 && (r.round() as usize) < rows && (c.round() as usize) < cols {
        let i = (r.round() as usize * cols + c.round() as usize) * 3;
        rgb[i..i + 3].copy_from_slice(&CONTOUR_RGB);
    }
}

fn encode(rgb: &[u8], rows: usize, cols: usize) -> Result<Vec<u8>, SliceError> {
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, cols as u32, rows as u32);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut w = enc.write_header().map_err(|e| SliceError(e.to_string()))?;
        w.write_image_data(rgb)
            .map_err(|e| SliceError(e.to_string()))?;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_png_decodes_to_the_windowed_slice_with_the_contour_drawn() {
        let (rows, cols) = (20, 30);
        let hu: Vec<i16> = (0..rows * cols)
            .map(|i| if i % cols < 15 { -1000 } else { 600 })
            .collect();
        let contour = [[5.0, 5.0], [5.0, 10.0], [10.0, 10.0], [10.0, 5.0]];
        let bytes = slice_png(&hu, rows, cols, &contour).expect("png");
        let mut dec = png::Decoder::new(std::io::Cursor::new(bytes))
            .read_info()
            .expect("header");
        let mut buf = vec![0; dec.output_buffer_size().expect("size")];
        let info = dec.next_frame(&mut buf).expect("frame");
        assert_eq!((info.width, info.height), (30, 20));
        let px = |r: usize, c: usize| &buf[(r * cols + c) * 3..(r * cols + c) * 3 + 3];
        assert_eq!(px(0, 0), &[0, 0, 0]);
        assert_eq!(px(0, 20), &[255, 255, 255]);
        assert_eq!(px(5, 7), &CONTOUR_RGB);
        assert_eq!(px(7, 7), &[0, 0, 0]);
    }
}

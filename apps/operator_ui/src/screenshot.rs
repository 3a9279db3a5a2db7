//! The window as a PNG (`--screenshot`), read back from the renderer.

use std::path::Path;

/// Writing the PNG failed.
#[derive(Debug, thiserror::Error)]
pub enum ScreenshotError {
    /// The file.
    #[error("cannot write {path}: {source}")]
    Io {
        /// Where.
        path: String,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The encoder.
    #[error("cannot encode {path} as PNG: {source}")]
    Encode {
        /// Where.
        path: String,
        /// Why.
        #[source]
        source: png::EncodingError,
    },
}

/// Write `image` (RGBA) to `path` as PNG, through a temporary file so that
/// a reader never sees half a picture.
pub fn write_png(image: &egui::ColorImage, path: &Path) -> Result<(), ScreenshotError> {
    let io = |source| ScreenshotError::Io {
        path: path.display().to_string(),
        source,
    };
    let enc = |source| ScreenshotError::Encode {
        path: path.display().to_string(),
        source,
    };
    let tmp = path.with_extension("png.part");
    let file = std::fs::File::create(&tmp).map_err(io)?;
    let [w, h] = image.size;
    let mut encoder = png::Encoder::new(std::io::BufWriter::new(file), w as u32, h as u32);
    encoder.set_color(png::ColorType::Rgba);
    encoder.set_depth(png::BitDepth::Eight);
    let mut writer = encoder.write_header().map_err(enc)?;
    let bytes: Vec<u8> = image.pixels.iter().flat_map(|c| c.to_array()).collect();
    writer.write_image_data(&bytes).map_err(enc)?;
    writer.finish().map_err(enc)?;
    std::fs::rename(&tmp, path).map_err(io)
}

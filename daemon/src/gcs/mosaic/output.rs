//! The mosaic on disk: an RGBA PNG (transparent where nothing was painted)
//! and its world file in WGS84 degrees, each written through a temporary
//! file and renamed so a reader never sees half of one.

use super::{Mosaic, MosaicError};
use std::io::Write;
use std::path::Path;

impl Mosaic {
    /// ESRI world file (`.pgw`): x pixel size in degrees of longitude, two
    /// rotation terms (0: north up), −y pixel size in degrees of latitude,
    /// then lon and lat of the top-left pixel's centre.
    pub fn world_file(&self) -> String {
        let (dlat, dlon) = self.frame.map_or((0.0, 0.0), |f| f.deg_per_m());
        let g = self.canvas.gsd_m;
        let (lat, lon) = self.lat_lon_of_pixel(0.0, 0.0);
        format!("{}\n0\n0\n{}\n{}\n{}\n", g * dlon, -g * dlat, lon, lat)
    }

    /// The canvas as PNG bytes (RGBA, 8 bit).
    pub fn png_bytes(&self) -> Result<Vec<u8>, MosaicError> {
        let (w, h) = self.size();
        if w == 0 || h == 0 {
            return Err(MosaicError::Empty);
        }
        let mut out = Vec::new();
        let mut enc = png::Encoder::new(&mut out, w, h);
        enc.set_color(png::ColorType::Rgba);
        enc.set_depth(png::BitDepth::Eight);
        let mut wr = enc.write_header()?;
        wr.write_image_data(&self.canvas.rgba)?;
        wr.finish()?;
        Ok(out)
    }

    /// Writes `dir/mosaic.png` and `dir/mosaic.pgw`.
    pub fn write(&self, dir: &Path) -> Result<(), MosaicError> {
        let png = self.png_bytes()?;
        write_atomic(&dir.join("mosaic.png"), &png)?;
        write_atomic(&dir.join("mosaic.pgw"), self.world_file().as_bytes())
    }
}

fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), MosaicError> {
    let io = |source| MosaicError::Io {
        path: path.to_path_buf(),
        source,
    };
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = path.with_file_name(format!(".{name}.tmp"));
    let mut f = std::fs::File::create(&tmp).map_err(io)?;
    f.write_all(bytes).map_err(io)?;
    f.sync_all().map_err(io)?;
    drop(f);
    std::fs::rename(&tmp, path).map_err(io)
}

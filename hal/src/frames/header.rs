//! The fixed header every frame sample carries in shared memory.

use crate::camera::PixelFormat;
use iceoryx2::prelude::ZeroCopySend;

/// Header of a frame sample; the pixels follow as the sample's `[u8]` payload.
/// `#[repr(C)]` with explicit widths: it is read by other processes.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
pub struct FrameHeader {
    /// Camera index in the airframe file.
    pub camera_id: u32,
    /// Pixel format as a V4L2 fourcc (little-endian `b"YUYV"` etc.).
    pub pixel_format: u32,
    pub sequence: u64,
    /// Capture time on the daemon's monotonic clock.
    pub timestamp_ns: u64,
    pub width: u32,
    pub height: u32,
    /// Bytes per (luma) row.
    pub stride: u32,
    /// Bytes of the payload that hold the frame.
    pub len: u32,
}

impl FrameHeader {
    /// Fourcc code of a pixel format.
    pub fn code(f: PixelFormat) -> u32 {
        u32::from_le_bytes(crate::camera::v4l2::negotiate::fourcc(f))
    }

    /// The pixel format, when the code is one we know.
    pub fn format(&self) -> Option<PixelFormat> {
        crate::camera::v4l2::negotiate::from_fourcc(self.pixel_format.to_le_bytes())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout_is_stable() {
        assert_eq!(std::mem::size_of::<FrameHeader>(), 40);
        assert_eq!(std::mem::align_of::<FrameHeader>(), 8);
        let h = FrameHeader {
            pixel_format: FrameHeader::code(PixelFormat::Nv12),
            ..FrameHeader::default()
        };
        assert_eq!(h.format(), Some(PixelFormat::Nv12));
        assert_eq!(&h.pixel_format.to_le_bytes(), b"NV12");
    }
}

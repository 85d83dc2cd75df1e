//! `halo gcs --live ADDR`: the station over the Foxglove WebSocket protocol,
//! for Foxglove's Map panel: `/gcs/targets` (`foxglove.GeoJSON`, the fused
//! targets as in targets.geojson), `/gcs/vehicles` (`foxglove.LocationFix`,
//! one per vehicle with a pose, `frame_id` = vehicle id) and `/gcs/mosaic`
//! (`foxglove.CompressedImage`, the mosaic PNG whenever it is rewritten).
//! The SDK's per-client queue is bounded; a slow client loses messages.

use foxglove::messages::{CompressedImage, GeoJson, LocationFix};
use foxglove::{Channel, ChannelBuilder, Context};
use halo_hal::clock::unix_ns;
use halo_hal::recording::proto::stamp;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex, PoisonError};

/// Messages queued per client before the oldest are dropped.
const CLIENT_QUEUE: usize = 64;

pub struct GcsLive {
    _ctx: Arc<Context>,
    server: Mutex<Option<foxglove::WebSocketServerHandle>>,
    port: u16,
    targets: Channel<GeoJson>,
    vehicles: Channel<LocationFix>,
    mosaic: Channel<CompressedImage>,
}

impl std::fmt::Debug for GcsLive {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GcsLive").finish_non_exhaustive()
    }
}

impl GcsLive {
    /// Binds now, so a taken port fails the start. Outside any tokio runtime.
    pub fn start(addr: SocketAddr) -> Result<Self, foxglove::FoxgloveError> {
        if !addr.ip().is_loopback() {
            tracing::warn!(%addr, "gcs live view on a non-loopback address");
        }
        let ctx = Context::new();
        let server = foxglove::WebSocketServer::new()
            .name("halo gcs")
            .context(&ctx)
            .bind(addr.ip().to_string(), addr.port())
            .message_backlog_size(CLIENT_QUEUE)
            .start_blocking()?;
        tracing::info!(
            "gcs live view at ws://{}:{} (Foxglove: Map panel)",
            addr.ip(),
            server.port()
        );
        Ok(Self {
            targets: ChannelBuilder::new("/gcs/targets").context(&ctx).build(),
            vehicles: ChannelBuilder::new("/gcs/vehicles").context(&ctx).build(),
            mosaic: ChannelBuilder::new("/gcs/mosaic").context(&ctx).build(),
            _ctx: ctx,
            port: server.port(),
            server: Mutex::new(Some(server)),
        })
    }

    pub fn port(&self) -> u16 {
        self.port
    }

    pub fn targets(&self, geojson: &serde_json::Value) {
        self.targets.log(&GeoJson {
            geojson: geojson.to_string(),
        });
    }

    /// One vehicle's last pose.
    pub fn vehicle(&self, id: &str, lat_deg: f64, lon_deg: f64, alt_m: f64, yaw_deg: f64) {
        self.vehicles.log(&LocationFix {
            timestamp: stamp(unix_ns()),
            frame_id: id.to_string(),
            latitude: lat_deg,
            longitude: lon_deg,
            altitude: alt_m,
            heading: Some(yaw_deg.to_radians()),
            ..LocationFix::default()
        });
    }

    pub fn mosaic(&self, png: Vec<u8>) {
        self.mosaic.log(&CompressedImage {
            timestamp: stamp(unix_ns()),
            frame_id: "mosaic".into(),
            data: png.into(),
            format: "png".into(),
        });
    }

    /// Stops the server (once; later calls do nothing).
    pub fn close(&self) {
        let s = self
            .server
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .take();
        if let Some(s) = s {
            drop(s.stop());
        }
    }
}

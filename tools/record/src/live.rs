//! The live view: the same Foxglove channels as a recording's, served over the Foxglove
//! WebSocket protocol on a local port (`vigil run --foxglove PORT`, `vigil record --foxglove
//! PORT`), for Foxglove or any client of that protocol. Messages go to connected clients only;
//! with none connected a view costs its encoding and nothing else.

use std::sync::Arc;

use foxglove::{ChannelBuilder, PartialMetadata, RawChannel, Schema, WebSocketServerHandle};
use thiserror::Error;

use crate::viz::View;

/// Errors starting the live view.
#[derive(Debug, Error)]
pub enum LiveError {
    #[error("serving the live view on {host}:{port}: {detail}")]
    Serve {
        host: String,
        port: u16,
        detail: String,
    },
}

/// A running live view.
pub struct Live {
    server: Option<WebSocketServerHandle>,
    channels: Vec<Arc<RawChannel>>,
    /// Channels and server reach each other through it: it lives as long as they do.
    _context: Arc<foxglove::Context>,
}

impl Live {
    /// Serve on `host:port` (port 0: any free one, see [`Live::port`]).
    pub fn start(host: &str, port: u16) -> Result<Self, LiveError> {
        let err = |detail: String| LiveError::Serve {
            host: host.into(),
            port,
            detail,
        };
        let ctx = foxglove::Context::new();
        let server = ctx
            .websocket_server()
            .name(format!("vigil {}", env!("CARGO_PKG_VERSION")))
            .bind(host, port)
            .start_blocking()
            .map_err(|e| err(e.to_string()))?;
        let channels = View::ALL
            .into_iter()
            .map(|v| {
                let (name, encoding, data, message_encoding) = v.schema();
                ChannelBuilder::new(v.channel())
                    .context(&ctx)
                    .message_encoding(message_encoding)
                    .schema(Schema::new(name, encoding, data))
                    .build_raw()
                    .map_err(|e| err(e.to_string()))
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self {
            server: Some(server),
            channels,
            _context: ctx,
        })
    }

    /// The port served.
    pub fn port(&self) -> u16 {
        self.server.as_ref().map_or(0, |s| s.port())
    }

    /// Whether any client is connected (the views need not be built otherwise).
    pub fn has_clients(&self) -> bool {
        self.server.as_ref().is_some_and(|s| s.client_count() > 0)
    }

    /// Send an encoded message of `v` to the connected clients.
    pub fn view(&self, v: View, log_ns: u64, data: &[u8]) {
        self.channels[v as usize].log_with_meta(
            data,
            PartialMetadata {
                log_time: Some(log_ns),
            },
        );
    }
}

impl Drop for Live {
    fn drop(&mut self) {
        if let Some(s) = self.server.take() {
            let _ = s.stop();
        }
    }
}

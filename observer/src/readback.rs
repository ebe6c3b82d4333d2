//! Reading a run's recording back: which channels it holds, what the observer was told about
//! the mission, and the world's ground truth decoded from the raw `world/state` payloads
//! (bit for bit what the world published).

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{bail, Context};
use skein_protocol::{decode, WorldState};

use crate::record::MissionInfo;

/// The recording's file name inside a run directory.
pub const RECORDING: &str = "recording.mcap";

#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChannelInfo {
    pub message_encoding: String,
    /// (name, encoding) of the schema, if the channel has one.
    pub schema: Option<(String, String)>,
    pub messages: u64,
}

pub struct Recording {
    /// By topic.
    pub channels: BTreeMap<String, ChannelInfo>,
    pub mission: Option<MissionInfo>,
    /// Ground truth in arrival order.
    pub states: Vec<WorldState>,
    /// Set when the file ended early (the observer was killed): everything before is kept.
    pub truncated: Option<String>,
}

impl Recording {
    pub fn read(path: &Path) -> anyhow::Result<Recording> {
        let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
        let stream = mcap::MessageStream::new(&bytes)
            .with_context(|| format!("{}: not an MCAP file", path.display()))?;
        let mut rec = Recording {
            channels: BTreeMap::new(),
            mission: None,
            states: Vec::new(),
            truncated: None,
        };
        for m in stream {
            let m = match m {
                Ok(m) => m,
                Err(e) => {
                    rec.truncated = Some(e.to_string());
                    break;
                }
            };
            let ch = &m.channel;
            let info = rec
                .channels
                .entry(ch.topic.clone())
                .or_insert_with(|| ChannelInfo {
                    message_encoding: ch.message_encoding.clone(),
                    schema: ch.schema.as_ref().map(|s| (s.name.clone(), s.encoding.clone())),
                    messages: 0,
                });
            info.messages += 1;
            if ch.topic == "/mission" {
                rec.mission = serde_json::from_slice(&m.data).ok();
            } else if ch.message_encoding == "postcard" && ch.topic.ends_with("/world/state") {
                // A payload that does not decode was also dropped by every other reader.
                if let Ok(ws) = decode::<WorldState>(&m.data) {
                    rec.states.push(ws);
                }
            }
        }
        if rec.channels.is_empty() {
            match &rec.truncated {
                Some(e) => bail!("{}: no readable messages ({e})", path.display()),
                None => bail!("{}: the recording holds no messages", path.display()),
            }
        }
        // Lock-step worlds can publish a step twice (never, today) and the bus may reorder
        // across reconnects: keep one state per step, in step order.
        rec.states.sort_by_key(|s| s.step);
        rec.states.dedup_by_key(|s| s.step);
        Ok(rec)
    }
}

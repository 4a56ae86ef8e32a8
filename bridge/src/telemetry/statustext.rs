//! STATUSTEXT: the texts the vehicle says, chunked and flood-controlled.

use mavlink::dialects::common::{MavMessage, MavSeverity};

use crate::link::codec;
use crate::link::{Dest, Out};

/// STATUSTEXT: chunking (MAVLink 2's id and chunk_seq for texts over 50 bytes) and flood control.
#[derive(Debug, Clone, Default)]
pub struct StatusTexts {
    limiter: TextLimiter,
    /// The id of the last chunked STATUSTEXT (0: none yet).
    text_id: u16,
}

impl StatusTexts {
    /// Appends `text` (to every link) as one STATUSTEXT, or its chunks; logged too.
    pub fn say(&mut self, severity: MavSeverity, text: &str, out: &mut Vec<Out>) {
        tracing::info!("STATUSTEXT: {text}");
        let id = if text.len() > 50 {
            self.text_id = self.text_id.wrapping_add(1).max(1);
            self.text_id
        } else {
            0
        };
        for msg in codec::statustext_chunks(severity, text, id) {
            out.push(Out { to: Dest::All, msg });
        }
    }

    /// STATUSTEXTs dropped by the flood control so far.
    pub fn dropped(&self) -> u64 {
        self.limiter.dropped
    }

    /// Applies the flood control (at sim time `now`) to what was appended to `out` after `mark`.
    pub fn limit(&mut self, now: f64, out: &mut Vec<Out>, mark: usize) {
        let mut i = mark;
        let mut dropped_ids: Vec<u16> = Vec::new();
        while i < out.len() {
            let keep = match &out[i].msg {
                MavMessage::STATUSTEXT(t) if t.chunk_seq > 0 => {
                    // Later chunks of one long text go (or are dropped) with the first.
                    !dropped_ids.contains(&t.id)
                }
                MavMessage::STATUSTEXT(t) => {
                    let text = String::from_utf8_lossy(t.text.as_slice())
                        .trim_end_matches('\0')
                        .to_owned();
                    let ok = self.limiter.allow(now, &text);
                    if !ok && t.id != 0 {
                        dropped_ids.push(t.id);
                    }
                    ok
                }
                _ => true,
            };
            if keep {
                i += 1;
            } else {
                out.remove(i);
            }
        }
    }
}

/// STATUSTEXT flood control (sim time, so lockstep stays deterministic): the same text again within
/// [`TextLimiter::REPEAT_S`] is dropped, and at most [`TextLimiter::BURST`] texts go out at once,
/// refilled at [`TextLimiter::RATE_HZ`]. Dropped texts are counted.
#[derive(Debug, Clone, Default)]
struct TextLimiter {
    tokens: f64,
    last_s: f64,
    started: bool,
    recent: Vec<(f64, String)>,
    dropped: u64,
}

impl TextLimiter {
    const BURST: f64 = 10.0;
    const RATE_HZ: f64 = 2.0;
    const REPEAT_S: f64 = 1.0;

    fn allow(&mut self, now_s: f64, text: &str) -> bool {
        if !self.started {
            self.started = true;
            self.tokens = Self::BURST;
            self.last_s = now_s;
        }
        let dt = (now_s - self.last_s).max(0.0);
        self.tokens = (self.tokens + dt * Self::RATE_HZ).min(Self::BURST);
        self.last_s = now_s;
        self.recent.retain(|(t, _)| now_s - t < Self::REPEAT_S);
        if self.tokens < 1.0 || self.recent.iter().any(|(_, r)| r == text) {
            self.dropped += 1;
            return false;
        }
        self.tokens -= 1.0;
        self.recent.push((now_s, text.to_owned()));
        true
    }
}

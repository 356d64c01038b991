//! The names of the live mode (docs/METHOD.md §10.2): subjects, streams, buckets of
//! one rig, from a rig name checked once.

use std::fmt;

/// A rig's name: 1 to 64 of `A-Z a-z 0-9 _ -` (it becomes a subject token and
/// part of stream and bucket names, where a dot or a wildcard would change
/// their meaning).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Rig(String);

impl Rig {
    /// Checks a rig name; the error says what is wrong with it.
    pub fn new(name: &str) -> Result<Self, String> {
        if name.is_empty() || name.len() > 64 {
            return Err(format!("rig name '{name}' must have 1 to 64 characters"));
        }
        if let Some(c) = name.chars().find(|c| !(c.is_ascii_alphanumeric() || *c == '_' || *c == '-')) {
            return Err(format!("rig name '{name}' has '{c}': only letters, digits, '_' and '-' are allowed (it becomes a NATS subject token)"));
        }
        Ok(Self(name.to_string()))
    }

    /// The name.
    pub fn as_str(&self) -> &str {
        &self.0
    }

    /// `mvassoc.<rig>.frames.C<n>` (n 1-based).
    pub fn frames_subject(&self, camera: usize) -> String {
        format!("mvassoc.{}.frames.C{camera}", self.0)
    }

    /// Every camera's frames: `mvassoc.<rig>.frames.>`.
    pub fn frames_wildcard(&self) -> String {
        format!("mvassoc.{}.frames.>", self.0)
    }

    /// `mvassoc.<rig>.identities`.
    pub fn identities_subject(&self) -> String {
        format!("mvassoc.{}.identities", self.0)
    }

    /// `mvassoc.<rig>.dead`.
    pub fn dead_subject(&self) -> String {
        format!("mvassoc.{}.dead", self.0)
    }

    /// The stream that stores the frame messages.
    pub fn frames_stream(&self) -> String {
        format!("MVASSOC_{}_FRAMES", self.0)
    }

    /// The stream that stores the identities (deduplicated by message id).
    pub fn identities_stream(&self) -> String {
        format!("MVASSOC_{}_IDENTITIES", self.0)
    }

    /// The stream that stores the dead letters.
    pub fn dead_stream(&self) -> String {
        format!("MVASSOC_{}_DEAD", self.0)
    }

    /// `mvassoc_<rig>_state`: the associator's checkpoint.
    pub fn state_bucket(&self) -> String {
        format!("mvassoc_{}_state", self.0)
    }

    /// `mvassoc_<rig>_images`: images for the methods that need pixels.
    pub fn images_bucket(&self) -> String {
        format!("mvassoc_{}_images", self.0)
    }

    /// `mvassoc_<rig>_fused`: the object store holding `fused`'s window and
    /// samples beside the checkpoint (too large for a key-value entry).
    pub fn fused_bucket(&self) -> String {
        format!("mvassoc_{}_fused", self.0)
    }

    /// The frame message's id: `<rig>/C<n>/<frame>`.
    pub fn frame_msg_id(&self, camera: usize, frame: u32) -> String {
        format!("{}/C{camera}/{frame}", self.0)
    }

    /// The identities message's id: `<rig>/<frame>`.
    pub fn identities_msg_id(&self, frame: u32) -> String {
        format!("{}/{frame}", self.0)
    }

    /// The camera number of a frame subject of this rig (`None`: not one).
    pub fn camera_of_subject(&self, subject: &str) -> Option<usize> {
        let rest = subject.strip_prefix("mvassoc.")?.strip_prefix(self.0.as_str())?.strip_prefix(".frames.C")?;
        rest.parse().ok().filter(|n| *n >= 1 && !rest.starts_with('0') && !rest.starts_with('+'))
    }
}

impl fmt::Display for Rig {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rig_names_and_subjects() {
        let r = Rig::new("plaza-1_B").unwrap();
        assert_eq!(r.frames_subject(4), "mvassoc.plaza-1_B.frames.C4");
        assert_eq!(r.camera_of_subject("mvassoc.plaza-1_B.frames.C4"), Some(4));
        assert_eq!(r.camera_of_subject("mvassoc.plaza-1_B.frames.C04"), None);
        assert_eq!(r.camera_of_subject("mvassoc.plaza-1_B.frames.X"), None);
        assert_eq!(r.camera_of_subject("mvassoc.other.frames.C4"), None);
        assert_eq!(r.state_bucket(), "mvassoc_plaza-1_B_state");
        assert_eq!(r.frame_msg_id(3, 1234), "plaza-1_B/C3/1234");
        assert!(Rig::new("a.b").unwrap_err().contains("has '.'"));
        assert!(Rig::new("").is_err());
        assert!(Rig::new(&"x".repeat(65)).is_err());
        assert!(Rig::new("a*").is_err());
    }
}

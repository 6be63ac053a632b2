//! What a robot's vision-language model answered, where and when: [`Observation`] and its
//! [`Label`]. The observations CSV that holds them is `formats::observations`.

/// Metres ahead of the robot an answer is placed by default (`amg label --look-ahead`):
/// the middle of a front camera's useful range (the crowd replay, `amg_replay`, chose it).
pub const DEFAULT_LOOK_AHEAD: f64 = 2.5;

/// What the VLM answered.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Label {
    /// A crowd: 1.
    Crowd,
    /// No crowd: 0.
    Free,
    /// No usable answer: not fitted.
    Unknown,
}

impl Label {
    /// Parses `crowd|free|1|0|unknown`, case-insensitive.
    pub fn parse(s: &str) -> Option<Label> {
        match s.trim().to_ascii_lowercase().as_str() {
            "crowd" | "1" => Some(Label::Crowd),
            "free" | "0" => Some(Label::Free),
            "unknown" => Some(Label::Unknown),
            _ => None,
        }
    }

    /// The regression target: 1, 0, or `None` for unknown.
    pub fn value(&self) -> Option<f64> {
        match self {
            Label::Crowd => Some(1.0),
            Label::Free => Some(0.0),
            Label::Unknown => None,
        }
    }

    /// The name written to the CSV.
    pub fn as_str(&self) -> &'static str {
        match self {
            Label::Crowd => "crowd",
            Label::Free => "free",
            Label::Unknown => "unknown",
        }
    }
}

/// One pose-stamped answer.
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    /// Metres.
    pub x: f64,
    /// Metres.
    pub y: f64,
    /// The answer.
    pub label: Label,
    /// Time, seconds.
    pub t: Option<f64>,
    /// Heading, radians.
    pub yaw: Option<f64>,
    /// The layer it belongs to.
    pub layer: Option<String>,
    /// Divides the noise variance; 1 by default.
    pub weight: f64,
    /// The camera frame it came from.
    pub image: Option<String>,
    /// The model's raw answer.
    pub raw: Option<String>,
    /// The 1-based line of the CSV it was read from (0 when made in code).
    pub line: usize,
}

impl Observation {
    /// An observation at (x, y) with a label value of 1 (crowd) or otherwise 0 (free).
    pub fn new(x: f64, y: f64, value: f64) -> Self {
        let label = if value >= 0.5 {
            Label::Crowd
        } else {
            Label::Free
        };
        Self::labelled(x, y, label, None)
    }

    /// An answer `label` at (x, y) and time `t`, weight 1, nothing else known.
    pub fn labelled(x: f64, y: f64, label: Label, t: Option<f64>) -> Self {
        Observation {
            x,
            y,
            label,
            t,
            yaw: None,
            layer: None,
            weight: 1.0,
            image: None,
            raw: None,
            line: 0,
        }
    }
}

//! A claim of the thesis beside our number, and the build's commit every output records.

/// The commit this binary was built from (`git describe` at build time; "unknown" outside
/// a git tree).
pub const COMMIT: &str = env!("WBC_COMMIT");

/// A claim of the thesis beside our number.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Claim {
    /// What the thesis says.
    pub thesis: String,
    /// What we measured.
    pub ours: String,
    /// Whether ours agrees.
    pub holds: bool,
}

impl Claim {
    /// A claim.
    pub fn new(thesis: impl Into<String>, ours: impl Into<String>, holds: bool) -> Claim {
        Claim { thesis: thesis.into(), ours: ours.into(), holds }
    }
}

/// The claims as the terminal shows them: each verdict, the thesis's words, ours.
pub fn print_claims(claims: &[Claim]) {
    for c in claims {
        println!("  [{}] thesis: {}", if c.holds { "agrees" } else { "DIFFERS" }, c.thesis);
        println!("           ours:   {}", c.ours);
    }
}

/// A scenario's report: its named numbers (what CI compares with stored values), the
/// claims, the files written.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Report {
    /// The scenario.
    pub scenario: String,
    /// The variant.
    pub variant: String,
    /// The commit.
    pub commit: String,
    /// Named numbers.
    pub numbers: serde_json::Map<String, serde_json::Value>,
    /// The claims.
    pub claims: Vec<Claim>,
    /// Files written.
    pub outputs: Vec<String>,
}

impl Report {
    /// An empty report of `scenario` in `variant`.
    pub fn new(scenario: &str, variant: &str) -> Report {
        Report {
            scenario: scenario.into(),
            variant: variant.into(),
            commit: COMMIT.into(),
            numbers: Default::default(),
            claims: Vec::new(),
            outputs: Vec::new(),
        }
    }

    /// Records a named number.
    pub fn num(&mut self, key: &str, v: f64) {
        self.numbers.insert(key.into(), serde_json::json!(v));
    }

    /// Records a claim.
    pub fn claim(&mut self, thesis: impl Into<String>, ours: impl Into<String>, holds: bool) {
        self.claims.push(Claim::new(thesis, ours, holds));
    }

    /// The number `key` (NaN when absent or not a number).
    pub fn number(&self, key: &str) -> f64 {
        self.numbers.get(key).and_then(serde_json::Value::as_f64).unwrap_or(f64::NAN)
    }
}

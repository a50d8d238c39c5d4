//! A claim of the thesis beside our number, and the build's commit every output records.

/// The commit this binary was built from (`git describe` at build time; "unknown" outside
/// a git tree).
pub const COMMIT: &str = env!("WBC_COMMIT");

/// What a claim's verdict is checked against.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CheckedAgainst {
    /// A closed form: printed in the thesis, or derived from its equations.
    ClosedForm,
    /// An independent implementation (Pinocchio, iDynTree, MuJoCo, real YARP).
    Independent,
    /// What the thesis's own runs showed: a figure, a table, a statement of its text.
    ThesisResult,
    /// Our own earlier run: a regression check, nothing more.
    Regression,
    /// A baseline controller run beside ours in the same run (our claim, not the thesis's).
    Baseline,
}

impl CheckedAgainst {
    /// The short label the terminal shows.
    pub fn label(self) -> &'static str {
        match self {
            CheckedAgainst::ClosedForm => "closed form",
            CheckedAgainst::Independent => "independent implementation",
            CheckedAgainst::ThesisResult => "the thesis's result",
            CheckedAgainst::Regression => "our earlier run",
            CheckedAgainst::Baseline => "a baseline in the same run",
        }
    }
}

/// A claim of the thesis beside our number.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Claim {
    /// What the thesis says.
    pub thesis: String,
    /// What we measured.
    pub ours: String,
    /// Whether ours agrees.
    pub holds: bool,
    /// What the verdict is checked against.
    pub against: CheckedAgainst,
}

impl Claim {
    /// A claim.
    pub fn new(thesis: impl Into<String>, ours: impl Into<String>, holds: bool, against: CheckedAgainst) -> Claim {
        Claim { thesis: thesis.into(), ours: ours.into(), holds, against }
    }
}

/// A row that is not a claim of the thesis: a figure we report, with no verdict.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Info {
    /// What it is.
    pub what: String,
    /// What we measured.
    pub ours: String,
}

/// The claims as the terminal shows them: each verdict, the thesis's words, ours, and what
/// the verdict is checked against.
pub fn print_claims(claims: &[Claim]) {
    for c in claims {
        println!("  [{}] thesis: {}", if c.holds { "agrees" } else { "DIFFERS" }, c.thesis);
        println!("           ours:   {}", c.ours);
        println!("           against: {}", c.against.label());
    }
}

/// Information rows as the terminal shows them.
pub fn print_info(info: &[Info]) {
    for i in info {
        println!("  [info] {}", i.what);
        println!("         ours: {}", i.ours);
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
    /// Rows that are not claims of the thesis (no verdict).
    #[serde(default)]
    pub info: Vec<Info>,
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
            info: Vec::new(),
            outputs: Vec::new(),
        }
    }

    /// Records a named number.
    pub fn num(&mut self, key: &str, v: f64) {
        self.numbers.insert(key.into(), serde_json::json!(v));
    }

    /// Records a claim of the thesis, checked against the thesis's own result.
    pub fn claim(&mut self, thesis: impl Into<String>, ours: impl Into<String>, holds: bool) {
        self.claims.push(Claim::new(thesis, ours, holds, CheckedAgainst::ThesisResult));
    }

    /// Records a claim checked against `against`.
    pub fn claim_against(
        &mut self,
        against: CheckedAgainst,
        thesis: impl Into<String>,
        ours: impl Into<String>,
        holds: bool,
    ) {
        self.claims.push(Claim::new(thesis, ours, holds, against));
    }

    /// Records a row that is not a claim of the thesis (no verdict).
    pub fn info(&mut self, what: impl Into<String>, ours: impl Into<String>) {
        self.info.push(Info { what: what.into(), ours: ours.into() });
    }

    /// The number `key` (NaN when absent or not a number).
    pub fn number(&self, key: &str) -> f64 {
        self.numbers.get(key).and_then(serde_json::Value::as_f64).unwrap_or(f64::NAN)
    }
}

//! The study's models and experiments as data (docs/experiments.md): every model label in
//! report order with how it is trained, and every experiment with its sets, the models it
//! scores (the first is the one the others are compared with), its Holm family and how
//! its windows are scored. Scoring, the statistics, seed pooling, the report and the
//! pipeline read these tables; adding an experiment is an entry here plus, at most, a
//! scoring function.
use crate::models::ModelKind;

/// How a study obtains a model label's run folder (`<runs>/<label>`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Training {
    /// `zlik train --model KIND`.
    Kind(ModelKind),
    /// `zlik finetune` of another label's run on `seconds` of damaged test-vehicle driving.
    Finetune { of: &'static str, seconds: f64 },
}

#[derive(Clone, Copy, Debug)]
pub struct ModelEntry {
    pub label: &'static str,
    pub training: Training,
}

/// Every model of a study, in report (and training) order.
pub const MODELS: [ModelEntry; 10] = [
    ModelEntry { label: "zlik", training: Training::Kind(ModelKind::Zlik) },
    ModelEntry { label: "clean", training: Training::Kind(ModelKind::Clean) },
    ModelEntry { label: "monolithic", training: Training::Kind(ModelKind::Monolithic) },
    ModelEntry { label: "monolithic-large", training: Training::Kind(ModelKind::MonolithicLarge) },
    ModelEntry { label: "anycar", training: Training::Kind(ModelKind::Anycar) },
    // AnyCar's fine-tuning budgets (paper §IV, RQ1): 20 s, 5 and 10 minutes.
    ModelEntry { label: "anycar-ft-20s", training: Training::Finetune { of: "anycar", seconds: 20.0 } },
    ModelEntry { label: "anycar-ft-5m", training: Training::Finetune { of: "anycar", seconds: 300.0 } },
    ModelEntry { label: "anycar-ft-10m", training: Training::Finetune { of: "anycar", seconds: 600.0 } },
    // The two controls of "What the description buys" (docs/experiments.md).
    ModelEntry { label: "zlik-blind", training: Training::Kind(ModelKind::ZlikBlind) },
    ModelEntry { label: "zlik-health", training: Training::Kind(ModelKind::ZlikHealth) },
];

/// Model labels in report order.
pub fn model_order() -> impl Iterator<Item = &'static str> {
    MODELS.iter().map(|m| m.label)
}

/// The unseen FWD vehicle's test set (RQ1, RQ2).
pub const FWD_SET: &str = "test_fwd_test";
/// The training vehicle's test set (RQ3).
pub const RQ3_SET: &str = "train_4wd_test";
/// The 1/10-scale car (RQ4).
pub const RQ4_SET: &str = "scale_10th_rq4";
/// test_fwd_test's trials in words no training set uses, when generated.
pub const HELDOUT_SET: &str = "test_fwd_heldout_wording";
/// test_fwd_test's trials with the damage striking mid-drive, when generated.
pub const ONSET_SET: &str = "test_fwd_onset";

/// How an experiment scores its windows.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Scoring {
    /// Each model told its trial's own description: a table per class.
    Own,
    /// The reference model told each class's descriptions in turn: RQ3's matrix.
    Confusion,
    /// Windows around a mid-drive onset, each model told what the monitor says at the
    /// window's first future step, the reference also told "no damage" throughout;
    /// tables per time-since-onset bucket (`eval::onset`).
    Onset,
}

/// What the report shows beside an experiment's MSE table.
#[derive(Clone, Copy, Debug)]
pub struct ReportParts {
    /// The paper's overall figures as a last row.
    pub paper_row: bool,
    /// A bar figure of MSE per class (file stem).
    pub class_figure: Option<&'static str>,
    /// Per-channel tables and figures: (class, how the report names it).
    pub channels: &'static [(&'static str, &'static str)],
}

#[derive(Clone, Copy, Debug)]
pub struct Experiment {
    /// The key in `results.json` and in the seed tables.
    pub key: &'static str,
    /// The name in the report and of its Holm family on its usual set.
    pub name: &'static str,
    /// The report's heading after the name; `{set}` is replaced by the set.
    pub heading: &'static str,
    /// Its usual set, then the sets it also runs on when the dataset has them.
    pub sets: &'static [&'static str],
    /// Model labels scored, in report order; the first is compared with each other.
    pub models: &'static [&'static str],
    pub scoring: Scoring,
    pub report: ReportParts,
}

impl Experiment {
    pub fn usual_set(&self) -> &'static str {
        self.sets[0]
    }

    pub fn reference(&self) -> &'static str {
        self.models[0]
    }
}

const NO_PARTS: ReportParts = ReportParts { paper_row: false, class_figure: None, channels: &[] };

/// The experiments of docs/experiments.md, in report order.
pub const EXPERIMENTS: [Experiment; 6] = [
    Experiment {
        key: "rq1",
        name: "RQ1",
        heading: "zero-shot on `{set}`",
        sets: &[FWD_SET, HELDOUT_SET],
        models: &["zlik", "clean", "anycar", "anycar-ft-20s", "anycar-ft-5m", "anycar-ft-10m"],
        scoring: Scoring::Own,
        report: ReportParts { paper_row: true, class_figure: Some("rq1_classes"), channels: &[] },
    },
    Experiment {
        key: "rq2",
        name: "RQ2",
        heading: "state decomposition on `{set}`",
        sets: &[FWD_SET],
        models: &["zlik", "monolithic", "monolithic-large"],
        scoring: Scoring::Own,
        report: ReportParts {
            paper_row: true,
            class_figure: None,
            channels: &[("fall", "`fall`"), ("multi_tire_suspension", "`multi_tire_suspension`")],
        },
    },
    Experiment {
        key: "rq3",
        name: "RQ3",
        heading: "semantic grounding on `{set}` (ZLIK)",
        // On both wordings of test_fwd_test too: the wording's effect on grounding.
        sets: &[RQ3_SET, FWD_SET, HELDOUT_SET],
        models: &["zlik"],
        scoring: Scoring::Confusion,
        report: NO_PARTS,
    },
    Experiment {
        key: "rq4",
        name: "RQ4",
        heading: "cross-embodiment on `{set}` (all zero-shot)",
        sets: &[RQ4_SET],
        models: &["zlik", "clean", "monolithic", "monolithic-large", "anycar"],
        scoring: Scoring::Own,
        report: ReportParts {
            paper_row: false,
            class_figure: None,
            channels: &[
                ("tire_puncture", "front-left puncture"),
                ("broken_axle", "rear-left wheel removed (labelled broken_axle)"),
            ],
        },
    },
    Experiment {
        key: "controls",
        name: "Controls",
        heading:
            "what the description buys on `{set}`: ZLIK against ZLIK without it and told the true health",
        sets: &[FWD_SET],
        models: &["zlik", "zlik-blind", "zlik-health"],
        scoring: Scoring::Own,
        report: NO_PARTS,
    },
    Experiment {
        key: "onset",
        name: "Onset",
        heading: "damage that strikes mid-drive, on `{set}`",
        sets: &[ONSET_SET],
        models: &[
            "zlik",
            "monolithic",
            "monolithic-large",
            "clean",
            "anycar",
            "anycar-ft-20s",
            "anycar-ft-5m",
            "anycar-ft-10m",
            "zlik-blind",
            "zlik-health",
        ],
        scoring: Scoring::Onset,
        report: NO_PARTS,
    },
];

pub fn experiment(key: &str) -> Option<&'static Experiment> {
    EXPERIMENTS.iter().find(|e| e.key == key)
}

/// The Holm family of an experiment on a set: its name on its usual set, else with the
/// set named.
pub fn family(e: &Experiment, set: &str) -> String {
    match set {
        s if s == e.usual_set() => e.name.to_string(),
        HELDOUT_SET => format!("{} held-out wording", e.name),
        s => format!("{} on {s}", e.name),
    }
}

/// Every model label some per-class experiment scores on `set`, in report order.
pub fn models_on(set: &str) -> Vec<&'static str> {
    let wanted = |m: &str| {
        EXPERIMENTS
            .iter()
            .any(|e| e.scoring == Scoring::Own && e.sets.contains(&set) && e.models.contains(&m))
    };
    model_order().filter(|m| wanted(m)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every label an experiment names is a model of the registry, every fine-tune starts
    /// from a trained kind, and every kind is trained under exactly one label.
    #[test]
    fn the_tables_are_consistent() {
        let labels: Vec<&str> = model_order().collect();
        for e in &EXPERIMENTS {
            for m in e.models {
                assert!(labels.contains(m), "{}: unknown model {m}", e.key);
            }
        }
        for m in &MODELS {
            if let Training::Finetune { of, .. } = m.training {
                assert!(MODELS.iter().any(|x| x.label == of && matches!(x.training, Training::Kind(_))));
            }
        }
        for k in ModelKind::ALL {
            let n = MODELS.iter().filter(|m| m.training == Training::Kind(k)).count();
            assert_eq!(n, 1, "{k}");
        }
        assert_eq!(models_on(FWD_SET).len(), 10, "RQ1, RQ2 and the controls together score every model");
        assert_eq!(family(&EXPERIMENTS[0], HELDOUT_SET), "RQ1 held-out wording");
        assert_eq!(family(&EXPERIMENTS[2], FWD_SET), "RQ3 on test_fwd_test");
    }
}

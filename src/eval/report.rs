//! `report.md` (tables laid out like the paper's, its numbers beside ours), the figures,
//! and `results.json` (the same numbers, machine-readable).
#[cfg(test)]
use super::experiments::RQ3_SET;
use super::experiments::{family, model_order, Experiment, Scoring, EXPERIMENTS, HELDOUT_SET};
use super::stats::Comparison;
use super::study::{Results, SeedTable, Table, RQ3_CLASSES};
use crate::data::schema::DamageClass;
use crate::error::{Error, Result};
use crate::report::study_plots::{grouped_bars, heatmap, trajectories};
use std::fmt::Write;
use std::path::Path;

const CHANNELS: [&str; 6] = ["dx", "dy", "dz", "droll", "dpitch", "dyaw"];

/// Paper figures (BeamNG data; only ratios carry over), docs/experiments.md.
const PAPER_OVERALL: [(&str, f64); 4] =
    [("zlik", 0.50), ("clean", 1.59), ("anycar", 2.59), ("monolithic", 0.81)];

fn models_of(t: &Table) -> Vec<String> {
    in_report_order(t.values().flat_map(|r| r.keys()))
}

/// Model labels in report order; ZLIK told "no damage" stands beside ZLIK.
fn in_report_order<'a>(labels: impl Iterator<Item = &'a String>) -> Vec<String> {
    let present: std::collections::BTreeSet<&String> = labels.collect();
    let order =
        model_order().flat_map(|m| if m == "zlik" { vec![m, super::onset::NO_DAMAGE] } else { vec![m] });
    order.filter(|m| present.iter().any(|p| p == m)).map(|m| m.to_string()).collect()
}

fn class_rows(t: &Table) -> Vec<String> {
    let mut v: Vec<String> =
        DamageClass::ALL.iter().map(|c| c.name().to_string()).filter(|c| t.contains_key(c)).collect();
    v.push("overall".into());
    v
}

/// RQ3's diagnosis (`separation.rs`): can the text tell the classes apart at all?
fn separation_table(out: &mut String, sep: &super::separation::Separation, names: &[String]) {
    let _ = writeln!(out, "Damage representation z_x of the same trials' descriptions: distance between class centroids over the mean within-class distance (diagonal: that spread, in z units). Near 1 or below, the description cannot tell the two classes apart and their RQ3 cells tie.\n");
    let _ = writeln!(out, "| z_x | {} |", names.join(" | "));
    let _ = writeln!(out, "|---|{}", "---|".repeat(names.len()));
    for a in names {
        let cells: Vec<String> = names
            .iter()
            .map(|b| sep.get(a).and_then(|r| r.get(b)).map_or("–".into(), |v| format!("{v:.2}")))
            .collect();
        let _ = writeln!(out, "| {a} | {} |", cells.join(" | "));
    }
    let _ = writeln!(out);
}

/// The MSE table: mean ± std over windows, or with several seeds the mean over seeds
/// and its 95 % CI.
fn mse_table(out: &mut String, t: &Table, with_paper: bool, seeds: Option<&SeedTable>) {
    let models = models_of(t);
    if let Some(n) = seeds.and_then(|s| s.values().next()?.values().next()).map(|c| c.seeds.len()) {
        let _ = writeln!(out, "MSE: mean over {n} training seeds [95 % CI over seeds].\n");
    }
    let _ = writeln!(out, "| class | {} |", models.join(" | "));
    let _ = writeln!(out, "|---|{}", "---|".repeat(models.len()));
    for c in class_rows(t) {
        let cells: Vec<String> = models
            .iter()
            .map(|m| {
                let ci = seeds.and_then(|s| s.get(&c)?.get(m));
                match (t[&c].get(m), ci) {
                    (_, Some(ci)) => match (ci.ci_low, ci.ci_high) {
                        (Some(lo), Some(hi)) => format!("{:.3} [{lo:.3}, {hi:.3}]", ci.mean),
                        _ => format!("{:.3}", ci.mean),
                    },
                    (Some(s), None) => format!("{:.3} ± {:.3}", s.mse, s.mse_std),
                    (None, None) => "–".into(),
                }
            })
            .collect();
        let _ = writeln!(out, "| {c} | {} |", cells.join(" | "));
    }
    if with_paper {
        let cells: Vec<String> = models
            .iter()
            .map(|m| {
                PAPER_OVERALL.iter().find(|(p, _)| p == m).map_or("–".into(), |(_, v)| format!("{v:.2}"))
            })
            .collect();
        let _ = writeln!(out, "| *paper, overall* | {} |", cells.join(" | "));
    }
    let _ = writeln!(out, "\nPhysical error after integrating from the current pose (overall): position m (mean over 0.5 s / at 0.5 s), yaw rad (mean / at 0.5 s)\n");
    let _ = writeln!(out, "| model | pos mean | pos @0.5 s | yaw mean | yaw @0.5 s |\n|---|---|---|---|---|");
    for m in &models {
        if let Some(s) = t["overall"].get(m) {
            let _ = writeln!(
                out,
                "| {m} | {:.3} | {:.3} | {:.4} | {:.4} |",
                s.pos_err_m, s.pos_err_end_m, s.yaw_err_rad, s.yaw_err_end_rad
            );
        }
    }
}

/// The family's comparisons: a sentence per overall comparison (the words follow the
/// statistics), then every comparison in a table.
fn comparisons(out: &mut String, all: &[Comparison], family: &str) {
    let c: Vec<&Comparison> = all.iter().filter(|c| c.family == family).collect();
    let rq3 = family.starts_with("RQ3");
    if c.is_empty() {
        return;
    }
    let _ = writeln!(out, "\nPaired comparisons (bootstrap over test trials, pooled over seeds; p Holm-corrected over the {} comparisons of {family}; Δ = MSE of the first − the second, negative = the first predicts better; CIs are per comparison, unadjusted):\n", c.len());
    for x in c.iter().filter(|x| x.class == "overall") {
        let _ = writeln!(
            out,
            "- {}**{}** (Δ = {:+.4}, 95 % CI [{:+.4}, {:+.4}], {} trials)",
            x.bucket.as_ref().map_or(String::new(), |b| format!("*{b}*: ")),
            x.verdict(),
            x.effect,
            x.ci_low,
            x.ci_high,
            x.trials
        );
    }
    let _ = writeln!(out, "\n| class | comparison | MSE | Δ | 95 % CI | p |\n|---|---|---|---|---|---|");
    for x in &c {
        let _ = writeln!(
            out,
            "| {} | {} vs {} | {:.3} vs {:.3} | {:+.4} | [{:+.4}, {:+.4}] | {}{} |",
            x.bucket.as_ref().map_or(x.class.clone(), |b| format!("{}, {b}", x.class)),
            x.a,
            x.b,
            x.a_mse,
            x.b_mse,
            x.effect,
            x.ci_low,
            x.ci_high,
            x.p(),
            if x.significant() { " *" } else { "" }
        );
    }
    if rq3 {
        let _ = writeln!(
            out,
            "\nColumns whose true description beats every rival significantly: **{} of {}**.",
            columns_beating_every_rival(&c),
            RQ3_CLASSES.len()
        );
    }
    out.push('\n');
}

fn channel_table(out: &mut String, t: &Table, class: &str) {
    let Some(row) = t.get(class) else {
        let _ = writeln!(out, "(no `{class}` windows in this set)\n");
        return;
    };
    let _ = writeln!(out, "| model | {} |", CHANNELS.join(" | "));
    let _ = writeln!(out, "|---|{}", "---|".repeat(6));
    for m in models_of(t) {
        if let Some(s) = row.get(&m) {
            let cells: Vec<String> = s.channel_mse.iter().map(|v| format!("{v:.3}")).collect();
            let _ = writeln!(out, "| {m} | {} |", cells.join(" | "));
        }
    }
    out.push('\n');
}

fn bars_by_class(path: &Path, title: &str, t: &Table) -> Result<()> {
    let groups = class_rows(t);
    let series: Vec<(String, Vec<f64>)> = models_of(t)
        .into_iter()
        .map(|m| {
            let v = groups.iter().map(|c| t[c].get(&m).map_or(f64::NAN, |s| s.mse)).collect();
            (m, v)
        })
        .collect();
    grouped_bars(path, title, "MSE (normalised deltas)", &groups, &series)
}

fn bars_by_channel(path: &Path, title: &str, t: &Table, class: &str) -> Result<()> {
    let Some(row) = t.get(class) else { return Ok(()) };
    let groups: Vec<String> = CHANNELS.iter().map(|s| s.to_string()).collect();
    let series: Vec<(String, Vec<f64>)> = models_of(t)
        .into_iter()
        .filter_map(|m| row.get(&m).map(|s| (m.clone(), s.channel_mse.to_vec())))
        .collect();
    grouped_bars(path, title, "MSE (normalised)", &groups, &series)
}

/// An experiment's sets in report order: its usual set first, the held-out wording last.
fn usual_first<'a, V>(m: &'a std::collections::BTreeMap<String, V>, usual: &str) -> Vec<(&'a String, &'a V)> {
    let mut v: Vec<(&String, &V)> = m.iter().collect();
    v.sort_by_key(|(k, _)| (k.as_str() != usual, k.as_str() == HELDOUT_SET));
    v
}

/// `<stem>.png` for the experiment's usual set, `<stem>_<set>.png` for another.
fn figure_name(stem: &str, set: &str, usual: &str) -> String {
    if set == usual {
        format!("{stem}.png")
    } else {
        format!("{stem}_{set}.png")
    }
}

fn seeds<'a>(r: &'a Results, experiment: &str, set: &str) -> Option<&'a SeedTable> {
    r.seed_ci.get(experiment)?.get(set)
}

/// RQ3 columns (true classes) whose true description beats each rival: every comparison
/// of that column significant with a negative Δ (the report's "k of 4" claim).
fn columns_beating_every_rival(c: &[&Comparison]) -> usize {
    let beats = |col: &str| {
        let v: Vec<&&Comparison> = c.iter().filter(|x| x.class == col).collect();
        !v.is_empty() && v.iter().all(|x| x.significant() && x.effect < 0.0)
    };
    RQ3_CLASSES.iter().filter(|col| beats(col.name())).count()
}

/// Columns j of an RQ3 matrix (`values[description][true]`) whose diagonal cell is the
/// column's lowest: the true description predicts best.
fn dominant_columns(values: &[Vec<f64>]) -> usize {
    (0..values.len()).filter(|&j| values.iter().all(|row| values[j][j] <= row[j])).count()
}

/// A figure's line in the report, or a warning when it could not be drawn.
fn figure(md: &mut String, name: &str, res: Result<()>) {
    match res {
        Ok(()) => {
            let _ = writeln!(md, "![{name}]({name})\n");
        }
        Err(e) => log::warn!("figure {name} skipped: {e}"),
    }
}

/// A per-class experiment on each of its sets: the MSE table, its comparisons, and the
/// figures and per-channel tables the experiment asks for.
fn own_sections(md: &mut String, r: &Results, e: &Experiment, dir: &Path) {
    let Some(tables) = r.tables.get(e.key) else { return };
    for (set, t) in usual_first(tables, e.usual_set()) {
        let _ = writeln!(md, "## {} — {}\n", e.name, e.heading.replace("{set}", set));
        mse_table(md, t, e.report.paper_row, seeds(r, e.key, set));
        comparisons(md, &r.comparisons, &family(e, set));
        if let Some(stem) = e.report.class_figure {
            let png = figure_name(stem, set, e.usual_set());
            let title = format!("{}: MSE per damage class", e.name);
            figure(md, &png, bars_by_class(&dir.join(&png), &title, t));
        }
        for (class, label) in e.report.channels {
            let _ = writeln!(md, "\nPer channel, {label}:\n");
            channel_table(md, t, class);
            let png = figure_name(&format!("{}_channels_{class}", e.key), set, e.usual_set());
            let title = format!("{}: per channel, {}", e.name, label.replace('`', ""));
            figure(md, &png, bars_by_channel(&dir.join(&png), &title, t, class));
        }
    }
}

/// The onset experiment on each onset set: what the buckets mean, a table per bucket,
/// both comparison families and a figure of MSE by bucket.
fn onset_sections(md: &mut String, r: &Results, e: &Experiment, dir: &Path) {
    use super::onset::{BUCKETS, NO_DAMAGE};
    for (set, buckets) in &r.onset {
        let _ = writeln!(md, "## {} — {}\n", e.name, e.heading.replace("{set}", set));
        let _ = writeln!(md, "`{set}` is `test_fwd_test` trial for trial with the damage striking mid-drive at a seeded t₀ (a puncture deflates over 0.3–1 s, a suspension collapses over 0.1–0.3 s, a shaft, toe or a fall's damage lands at once). Each window is told what the health monitor says at its first future step; τ is the time from t₀ to that step. Buckets: *before* (τ < 0: the healthy sentence), *announced* (0 ≤ τ < 0.25 s: the damaged sentence, at most 4 of the history's steps damaged), *straddling* (0.25 s ≤ τ < the history's length), *settled* (the history wholly after t₀). Every window from 1 s before t₀ to 1 s into *settled* is scored. `{NO_DAMAGE}` is ZLIK told the trial's healthy sentence on every window.\n");
        for b in BUCKETS {
            let Some(t) = buckets.get(b) else { continue };
            let n = t.get("overall").and_then(|row| row.values().next()).map_or(0, |s| s.windows);
            let _ = writeln!(md, "### *{b}* ({n} windows)\n");
            mse_table(md, t, false, None);
            let _ = writeln!(md);
        }
        if let Some(shift) = r.onset_shift.get(set) {
            shift_table(md, shift);
        }
        comparisons(md, &r.comparisons, &family(e, set));
        comparisons(md, &r.comparisons, &format!("{} models", family(e, set)));
        if let Some(f) = r.flip.get(set) {
            flip_section(md, f);
            comparisons(md, &r.comparisons, "Flip");
        }
        if let Some(curve) = r.onset_k_curve.get(set) {
            k_curve_section(md, curve, &figure_name("onset_k_curve", set, e.usual_set()), dir);
            for part in ["primary", "by class", "health"] {
                comparisons(md, &r.comparisons, &format!("{} at k = 0, {part}", family(e, set)));
            }
        }
        let groups: Vec<String> = BUCKETS.iter().map(|b| b.to_string()).collect();
        let overall = |b: &str, m: &str| {
            buckets.get(b).and_then(|t| t.get("overall")?.get(m)).map_or(f64::NAN, |s| s.mse)
        };
        let series: Vec<(String, Vec<f64>)> =
            in_report_order(buckets.values().flat_map(|t| t.values().flat_map(|r| r.keys())))
                .into_iter()
                .map(|m| (m.clone(), BUCKETS.iter().map(|b| overall(b, &m)).collect()))
                .collect();
        let png = figure_name("onset_buckets", set, e.usual_set());
        figure(
            md,
            &png,
            grouped_bars(
                &dir.join(&png),
                "Onset: MSE by time since onset",
                "MSE (normalised deltas)",
                &groups,
                &series,
            ),
        );
    }
}

/// The flip test: does ZLIK's prediction follow the side the sentence states?
fn flip_section(md: &mut String, f: &super::flip::Flip) {
    let _ = writeln!(md, "Grounding at the moment: on the *announced* windows of one-corner damage ({} windows, {} trials), ZLIK told the true sentence and the same sentence with left and right swapped. *Closer*: the share of windows where the true side's predicted yaw drift over the horizon is closer to the car's than the flipped side's (95 % CI over trials; 50 % = the side does not matter). The side moves the drift by {:.4} rad on average.\n", f.windows, f.trials, f.mean_drift_change_rad);
    let _ = writeln!(md, "| class | closer |\n|---|---|");
    for (class, share) in &f.closer_by_class {
        let ci = match class.as_str() {
            "overall" => format!(" [{:.0}, {:.0}] %", 100.0 * f.closer_ci.0, 100.0 * f.closer_ci.1),
            _ => String::new(),
        };
        let _ = writeln!(md, "| {class} | {:.0} %{ci} |", 100.0 * share);
    }
    let _ = writeln!(md);
}

/// MSE against k, the damaged rows in the history: a table at a few k and the figure.
fn k_curve_section(md: &mut String, curve: &super::onset::KCurve, png: &str, dir: &Path) {
    if curve.is_empty() {
        return;
    }
    let _ = writeln!(md, "Where the history catches up: MSE of the damaged windows against k, the number of damaged rows in the history (k = 0: the sentence is spoken, the history is still healthy). `zlik-blind` is ZLIK trained without the text, `zlik-health` told the true health vector.
");
    let ks = [0usize, 1, 2, 5, 10, 20, 40];
    let models: Vec<&String> = curve.keys().collect();
    let _ = writeln!(
        md,
        "| k | {} |
|---|{}",
        models.iter().map(|m| m.as_str()).collect::<Vec<_>>().join(" | "),
        "---|".repeat(models.len())
    );
    for k in ks {
        let cells: Vec<String> = models
            .iter()
            .map(|m| curve[*m].iter().find(|p| p.k == k).map_or("—".into(), |p| format!("{:.3}", p.mse)))
            .collect();
        if cells.iter().all(|c| c == "—") {
            continue;
        }
        let _ = writeln!(md, "| {k} | {} |", cells.join(" | "));
    }
    let _ = writeln!(md);
    let series: Vec<(String, Vec<(f64, f64)>)> = super::onset::K_CURVE_MODELS
        .iter()
        .filter_map(|m| Some((m.to_string(), curve.get(*m)?.iter().map(|p| (p.k as f64, p.mse)).collect())))
        .collect();
    let axes = ("damaged history rows k", "MSE (normalised deltas)");
    figure(
        md,
        png,
        crate::report::study_plots::lines(
            &dir.join(png),
            "Onset: MSE against damaged history rows",
            axes,
            &series,
        ),
    );
}

/// How far the sentence moves ZLIK's prediction, beside the error it has to close.
fn shift_table(md: &mut String, t: &super::onset::ShiftTables) {
    use super::onset::{BUCKETS, NO_DAMAGE};
    let _ = writeln!(md, "How far the sentence moves ZLIK's prediction: *shift* is the mean squared difference between its predictions told the truth and told \"no damage\" (normalised units, like the MSE); *gain* is the share of the \"no damage\" error that telling the truth removes.\n");
    let _ = writeln!(md, "| bucket | class | windows | shift | zlik MSE | {NO_DAMAGE} MSE | gain |\n|---|---|---|---|---|---|---|");
    let rows = DamageClass::ALL.iter().map(|c| c.name()).chain(["overall"]);
    for b in BUCKETS {
        for (class, s) in rows.clone().filter_map(|c| Some((c, t.get(b)?.get(c)?))) {
            let gain = 1.0 - s.truth_mse / s.no_damage_mse;
            let _ = writeln!(
                md,
                "| {b} | {class} | {} | {:.4} | {:.3} | {:.3} | {:+.1} % |",
                s.windows,
                s.shift,
                s.truth_mse,
                s.no_damage_mse,
                100.0 * gain
            );
        }
    }
    let _ = writeln!(md);
}

/// RQ3's matrix on each set it ran on, with its margins, heat map, comparisons and the
/// z_x separation that explains ties.
fn confusion_sections(md: &mut String, r: &Results, e: &Experiment, dir: &Path) {
    for (set, m) in usual_first(&r.rq3, e.usual_set()) {
        let _ = writeln!(md, "## {} — {}\n", e.name, e.heading.replace("{set}", set));
        let _ = writeln!(md, "Rows: the description's class; columns: the true damage. A column is diagonal-dominant when the true description gives its lowest MSE.\n");
        let names: Vec<String> = RQ3_CLASSES.iter().map(|c| c.name().to_string()).collect();
        let _ = writeln!(md, "| description \\ true | {} |", names.join(" | "));
        let _ = writeln!(md, "|---|{}", "---|".repeat(names.len()));
        let mut values = vec![];
        for d in &names {
            let row: Vec<f64> =
                names.iter().map(|t| m.get(t).and_then(|c| c.get(d)).copied().unwrap_or(f64::NAN)).collect();
            let cells: Vec<String> = row.iter().map(|v| format!("{v:.3}")).collect();
            let _ = writeln!(md, "| {d} | {} |", cells.join(" | "));
            values.push(row);
        }
        let _ = writeln!(
            md,
            "\nDiagonal-dominant columns: **{} of {}**.\n",
            dominant_columns(&values),
            names.len()
        );
        if set == e.usual_set() {
            let _ = writeln!(md, "Margin of each column's true description over its closest rival (mean over trials of rival − own MSE ± standard error over trials; positive = the true description wins):\n");
            let _ =
                writeln!(md, "| true | closest rival | margin | ± s.e. | trials |\n|---|---|---|---|---|");
            for t in &names {
                if let Some(g) = r.rq3_margin.get(t) {
                    let _ = writeln!(
                        md,
                        "| {t} | {} | {:+.4} | {:.4} | {} |",
                        g.closest, g.margin, g.std_err, g.trials
                    );
                }
            }
            let _ = writeln!(md);
        }
        let png = figure_name("rq3_heatmap", set, e.usual_set());
        figure(
            md,
            &png,
            heatmap(
                &dir.join(&png),
                "RQ3: MSE, description vs true damage",
                &names,
                &names,
                &values,
                "true damage",
                "description",
            ),
        );
        comparisons(md, &r.comparisons, &family(e, set));
        if let Some(sep) = r.rq3_separation.get(set) {
            separation_table(md, sep, &names);
        }
    }
}

pub fn write(r: &Results, dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(Error::io(dir, "cannot create the report folder"))?;
    let json = serde_json::to_string_pretty(r).map_err(|e| Error::Invalid(format!("results.json: {e}")))?;
    crate::util::write_atomic(&dir.join("results.json"), json.as_bytes())?;
    let mut md = String::from("# ZLIK study report\n\n");
    let _ = writeln!(md, "Models: {}. Windows every {} steps of each test trial. Metric: MSE of deltas normalised with the damaged training set's statistics (one normaliser for every model), mean ± std over windows. `results.json` holds every number below (experiment → set → class → model → metric).\n", r.meta.get("models").map_or("", String::as_str), r.meta.get("eval_stride").map_or("?", String::as_str));
    if let Some(n) = r.meta.get("seeds") {
        let _ = writeln!(md, "Training seeds: {n} (each pre-training, text head and model trained {n} times on the same data; tables give the mean over seeds with a 95 % t-interval, comparisons pool the seeds per test trial).\n");
    }
    for e in &EXPERIMENTS {
        match e.scoring {
            Scoring::Own => own_sections(&mut md, r, e, dir),
            Scoring::Confusion => confusion_sections(&mut md, r, e, dir),
            Scoring::Onset => onset_sections(&mut md, r, e, dir),
        }
    }
    if r.comparisons.iter().any(|c| c.family == "Wording") {
        let _ = writeln!(md, "## Wording robustness (ZLIK)\n");
        let _ = writeln!(md, "`test_fwd_heldout_wording` is `test_fwd_test` trial for trial (the same physics), described in a vocabulary no training set uses: other templates, synonyms, corner phrases and severity words (`src/sim/describe.rs`). Models without text input score the same on both.");
        comparisons(&mut md, &r.comparisons, "Wording");
    }
    let _ =
        writeln!(md, "## Example trajectories (test_fwd_test, the window of median ZLIK error per class)\n");
    for (class, rows) in &r.examples {
        let truth = rows.first().map(|r| r.1.clone()).unwrap_or_default();
        let preds: Vec<(String, Vec<(f64, f64)>)> =
            rows.iter().map(|(l, _, p)| (l.clone(), p.clone())).collect();
        let name = format!("example_{class}.png");
        figure(
            &mut md,
            &name,
            trajectories(&dir.join(&name), &format!("{class}: 0.5 s ahead"), &truth, &preds),
        );
    }
    crate::util::write_atomic(&dir.join("report.md"), md.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cmp(class: &str, effect: f64, p_value: f64, trials: usize) -> Comparison {
        Comparison {
            family: "RQ3".into(),
            set: RQ3_SET.into(),
            class: class.into(),
            bucket: None,
            a: "true".into(),
            b: "rival".into(),
            a_mse: 0.1,
            b_mse: 0.1 - effect,
            effect,
            ci_low: effect - 0.01,
            ci_high: effect + 0.01,
            p_value,
            p_raw: p_value / 3.0,
            trials,
        }
    }

    /// The report's words follow the statistics: the direction from Δ, "significant"
    /// only under 0.05 after Holm, the bootstrap's floor as "≤", too few trials untested.
    #[test]
    fn verdicts_follow_the_statistics() {
        assert_eq!(cmp("x", -0.2, 0.03, 30).verdict(), "true < rival: significant, p = 0.030");
        assert_eq!(cmp("x", -0.2, 0.17, 30).verdict(), "true < rival: not significant, p = 0.170");
        assert_eq!(cmp("x", 0.2, 0.01, 30).verdict(), "true > rival: significant, p = 0.010");
        let mut floor = cmp("x", -0.2, 0.0004, 30);
        floor.p_raw = 1e-4;
        assert_eq!(floor.verdict(), "true < rival: significant, p ≤ 4.0e-4");
        assert!(cmp("x", -0.2, 1.0, 3).verdict().contains("not testable on 3 trials"));
    }

    /// "k of 4 columns beat every rival": a column counts only when all its comparisons
    /// are significant wins; a significant loss or one non-significant win spoils it.
    #[test]
    fn a_column_beats_every_rival_only_with_every_comparison_won() {
        let c = [
            cmp("fall", -0.1, 0.01, 30),
            cmp("fall", -0.2, 0.001, 30),
            cmp("none", -0.1, 0.01, 30),
            cmp("none", -0.1, 0.2, 30),
            cmp("broken_axle", 0.1, 0.01, 30),
            cmp("multi_tire_suspension", -0.3, 0.001, 30),
        ];
        assert_eq!(columns_beating_every_rival(&c.iter().collect::<Vec<_>>()), 2);
        assert_eq!(columns_beating_every_rival(&[]), 0);
    }

    /// "Diagonal-dominant columns": the true description's cell is its column's lowest
    /// (a tie counts, as the RQ3 sentence says "lowest").
    #[test]
    fn dominant_columns_have_their_lowest_cell_on_the_diagonal() {
        let v = vec![vec![0.1, 0.5, 0.3], vec![0.2, 0.4, 0.3], vec![0.3, 0.6, 0.3]];
        // Column 0: 0.1 lowest; column 1: 0.4 lowest; column 2: 0.3 ties its rivals.
        assert_eq!(dominant_columns(&v), 3);
        let v = vec![vec![0.2, 0.5], vec![0.1, 0.4]];
        assert_eq!(dominant_columns(&v), 1);
    }
}

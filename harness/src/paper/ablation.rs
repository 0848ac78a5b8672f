//! The ablation ladder on the test set: every rung of `harness tune --controller` (tuned alike,
//! docs/tuning.md "The ablation ladder") on the same test stages at every reference. `ablation.csv`
//! and the report's section on what each part of FOSMC contributes.
use std::fmt::Write as _;

use anyhow::Result;

use super::{ladder_order, reference_label, Gains, Group, SuiteResults, SuiteRun, TEST_REFERENCES, TUNED_CONTROLLERS};
use crate::experiment::robust::{SampleRow, SummaryRow};
use crate::experiment::stats::paired_median_ratio;
use crate::experiment::study::summarize;
use crate::experiment::{prepare, LoadedFmus};
use crate::hil::PlantArgs;

/// One rung at one reference on the test set.
#[derive(Debug, Clone)]
pub struct AblationRow {
    pub rung: &'static str,
    pub reference: String,
    pub summary: SummaryRow,
    /// The median of the per-stage RMS ratios rung / FOSMC and its 95 % bootstrap interval.
    pub vs_fosmc: (f64, f64, f64),
}

/// The tuned runs of a rung on the test stages at reference `f`, by stage.
fn runs<'a>(r: &'a SuiteResults, rung: &str, f: Option<f64>) -> Vec<&'a SuiteRun> {
    let group = if TUNED_CONTROLLERS.contains(&rung) { Group::Robust } else { Group::Ablation };
    let mut v: Vec<&SuiteRun> =
        r.all(Gains::Tuned, group, rung).into_iter().filter(|x| x.spec.frequency_hz == f).collect();
    v.sort_by_key(|x| x.spec.sample);
    v
}

/// The paired ratio a / b of two rungs' RMS on the same stages (diverged runs: +inf), or None when
/// either did not run there.
pub fn pair(r: &SuiteResults, a: &str, b: &str, f: Option<f64>) -> Option<(f64, f64, f64)> {
    let rms = |c| -> Vec<(Option<u64>, f64)> {
        runs(r, c, f).iter().map(|x| (x.spec.sample, x.summary().metrics.rms_um)).collect()
    };
    let (xa, xb) = (rms(a), rms(b));
    if xa.is_empty() || xa.iter().map(|x| x.0).ne(xb.iter().map(|x| x.0)) {
        return None;
    }
    let v = |x: &[(Option<u64>, f64)]| x.iter().map(|x| x.1).collect::<Vec<f64>>();
    Some(paired_median_ratio(&v(&xa), &v(&xb), 0.95, 1))
}

/// Every rung at every reference (empty without the test set).
pub fn ablation(r: &SuiteResults) -> Result<Vec<AblationRow>> {
    if r.set.is_none() {
        return Ok(Vec::new());
    }
    let fmus =
        LoadedFmus::load(&r.options.fmu_dir.join("PiezoStage.fmu"), &r.options.fmu_dir.join("StageController.fmu"))?;
    let mut out = Vec::new();
    for f in TEST_REFERENCES {
        for rung in ladder_order() {
            let xs = runs(r, rung.name, f);
            let Some(first) = xs.first() else { continue };
            // The verdicts are measured against the reference's own scale, as the test set's are.
            let p = prepare(&first.spec.scenario, &PlantArgs::default(), Some(&fmus))?;
            let scale = crate::experiment::metrics::ReferenceScale::of(&p)?;
            let rows: Vec<SampleRow> = xs
                .iter()
                .map(|x| {
                    let values =
                        x.spec.stage.as_ref().map(|st| st.values.iter().map(|v| v.1).collect()).unwrap_or_default();
                    SampleRow::of(x.spec.sample.unwrap_or(0), 0, values, x.summary(), &scale)
                })
                .collect();
            let summary = summarize(rung.name, &rows.iter().collect::<Vec<_>>());
            let vs_fosmc = pair(r, rung.name, "FOSMC", f).unwrap_or((f64::NAN, f64::NAN, f64::NAN));
            out.push(AblationRow { rung: rung.name, reference: reference_label(f), summary, vs_fosmc });
        }
    }
    Ok(out)
}

/// ablation.csv.
pub fn csv(rows: &[AblationRow]) -> String {
    let mut s = String::from(
        "controller,reference,stages,median_rms_um,p90_rms_um,worst_rms_um,degraded_pct,degraded_ci_lo_pct,\
         degraded_ci_hi_pct,diverged_pct,diverged_ci_lo_pct,diverged_ci_hi_pct,ratio_vs_fosmc,ratio_ci_lo,ratio_ci_hi\n",
    );
    for a in rows {
        let x = &a.summary;
        let _ = writeln!(
            s,
            "{},{},{},{:?},{:?},{:?},{:?},{:?},{:?},{:?},{:?},{:?},{:?},{:?},{:?}",
            a.rung,
            a.reference,
            x.samples,
            x.median_rms_um,
            x.p90_rms_um,
            x.worst_rms_um,
            x.degraded_pct,
            x.degraded_ci_lo_pct,
            x.degraded_ci_hi_pct,
            x.diverged_pct,
            x.diverged_ci_lo_pct,
            x.diverged_ci_hi_pct,
            a.vs_fosmc.0,
            a.vs_fosmc.1,
            a.vs_fosmc.2
        );
    }
    s
}

/// What each part contributes: (part, the rung without it, the rung with it). The ratio without /
/// with above 1 says the part helps.
pub const CONTRIBUTIONS: [(&str, &str, &str); 5] = [
    ("the fractional order (r)", "ISMC-2P", "FOSMC"),
    ("the two-power reaching law", "FOSMC-LIN", "FOSMC"),
    ("the adaptive disturbance bound", "FOSMC", "AFOSMC"),
    ("the inverse-model feedforward", "PID", "FF-PI"),
    ("SMC's boundary layer", "SMC", "SMC-BL"),
];

fn ratio_text(x: (f64, f64, f64)) -> String {
    format!("{:.3} [{:.3}, {:.3}]", x.0, x.1, x.2)
}

/// Where a part helps (the whole interval above 1), hurts (below 1) or has no clear effect.
fn verdict(pairs: &[(String, (f64, f64, f64))]) -> String {
    let at = |keep: &dyn Fn(&(f64, f64, f64)) -> bool| -> Vec<&str> {
        pairs.iter().filter(|(_, x)| keep(x)).map(|(f, _)| f.as_str()).collect()
    };
    let (helps, hurts) = (at(&|x| x.1 > 1.0), at(&|x| x.2 < 1.0));
    let unclear = pairs.len() - helps.len() - hurts.len();
    let mut parts = Vec::new();
    if !helps.is_empty() {
        parts.push(format!("helps at {}", helps.join(", ")));
    }
    if !hurts.is_empty() {
        parts.push(format!("hurts at {}", hurts.join(", ")));
    }
    if unclear > 0 {
        parts.push(format!("no clear effect at {unclear} reference(s)"));
    }
    let mut s = parts.join("; ");
    if let Some(c) = s.get_mut(0..1) {
        c.make_ascii_uppercase();
    }
    s + "."
}

/// The report's section (nothing without the test set's ladder).
pub fn section(w: &mut String, r: &SuiteResults, rows: &[AblationRow]) {
    if rows.is_empty() {
        return;
    }
    let _ = writeln!(
        w,
        "\n### What each part of FOSMC contributes: the ablation ladder (`ablation.csv`)\n\n\
         Every rung of `harness tune --controller` tuned by the same robust protocol (the files in `scenarios/tuned/`), \
         judged on the same {} test stages. Median RMS in µm, and in brackets the median of the per-stage ratios to \
         tuned FOSMC with its 95 % bootstrap interval (below 1: better than FOSMC); then the degraded and diverged \
         shares of the test stages.\n",
        r.options.robust_samples()
    );
    let refs: Vec<String> = TEST_REFERENCES.iter().map(|f| reference_label(*f)).collect();
    let _ = writeln!(w, "| rung | {} | failed (degraded + diverged) |", refs.join(" | "));
    let _ = writeln!(w, "|---|{}---|", "---|".repeat(refs.len()));
    for rung in ladder_order() {
        let mine: Vec<&AblationRow> = rows.iter().filter(|a| a.rung == rung.name).collect();
        if mine.is_empty() {
            continue;
        }
        let cells: Vec<String> = refs
            .iter()
            .map(|f| match mine.iter().find(|a| &a.reference == f) {
                Some(a) if a.rung == "FOSMC" => format!("{:.4}", a.summary.median_rms_um),
                Some(a) => format!("{:.4} ({})", a.summary.median_rms_um, ratio_text(a.vs_fosmc)),
                None => "–".into(),
            })
            .collect();
        let failed: Vec<String> = mine
            .iter()
            .map(|a| format!("{} {:.1} + {:.1} %", a.reference, a.summary.degraded_pct, a.summary.diverged_pct))
            .collect();
        let _ = writeln!(w, "| {} | {} | {} |", rung.name, cells.join(" | "), failed.join(", "));
    }
    let _ = writeln!(
        w,
        "\nEach part, as the median per-stage ratio of the RMS without it to the RMS with it (above 1: the part \
         helps), with its 95 % interval:\n"
    );
    for (part, without, with) in CONTRIBUTIONS {
        let pairs: Vec<(String, (f64, f64, f64))> = TEST_REFERENCES
            .iter()
            .filter_map(|f| pair(r, without, with, *f).map(|x| (reference_label(*f), x)))
            .collect();
        if pairs.is_empty() {
            continue;
        }
        let cells: Vec<String> = pairs.iter().map(|(f, x)| format!("{f} {}", ratio_text(*x))).collect();
        let _ = writeln!(w, "- {part} ({without} / {with}): {}. {}", cells.join("; "), verdict(&pairs));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_part_helps_or_hurts_only_where_its_whole_interval_says_so() {
        let p = |f: &str, m, lo, hi| (f.to_string(), (m, lo, hi));
        let v = verdict(&[p("1hz", 1.2, 1.1, 1.3), p("50hz", 0.8, 0.7, 0.9), p("100hz", 1.01, 0.98, 1.04)]);
        assert_eq!(v, "Helps at 1hz; hurts at 50hz; no clear effect at 1 reference(s).");
        assert_eq!(verdict(&[p("triangle", 2.0, 1.5, 2.5)]), "Helps at triangle.");
    }
}

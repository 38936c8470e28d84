//! `levsim tune`: arguments, the plant set, the progress bar, the tuned controller file and
//! the report (the tuning is `analysis::tune`).
use anyhow::{Context, Result};
use std::fmt::Write as _;
use std::path::PathBuf;

use super::emit;
use levsim_analysis::interlacing::parity_interlacing;
use levsim_analysis::margins::{self, Grid};
use levsim_analysis::robust::StudyResult;
use levsim_analysis::tune::{self, TuneOptions, TuneResult};
use levsim_analysis::tune_objective::{Goal, PlantSet, PlantSetSpec};
use levsim_control::closed_loop::MimoController;
use levsim_control::config::ControllerConfig;
use levsim_control::export::PoleSummary;
use levsim_model::{params::Params, system::CoupledSystem, uncertainty};

#[derive(clap::Args)]
pub struct TuneArgs {
    /// Plant parameters (TOML) with an optional `[uncertainty]` section (else the default
    /// tolerances).
    #[arg(long)]
    config: Option<PathBuf>,
    /// The controller to start from (TOML or .json, the reference loops' form); the
    /// reference controller without it.
    #[arg(long)]
    controller_config: Option<PathBuf>,
    /// Plants besides the nominal: the first N draws of `levsim robust --seed SEED`, or with
    /// --worst-of the N worst samples of that study.
    #[arg(long, default_value_t = 20, value_parser = clap::value_parser!(u64).range(0..=10_000))]
    samples: u64,
    /// A `levsim robust -o` result: tune on its plant, with its --samples worst draws (the
    /// unstable ones first, then the smallest input margins) beside the nominal.
    #[arg(long, value_name = "RESULT.json", conflicts_with = "config")]
    worst_of: Option<PathBuf>,
    /// Seed of the plant draws and of the optimizer.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Keep every controller pole strictly stable (the tilt pole in the left half plane).
    #[arg(long)]
    stable: bool,
    /// Tune a lead/lag C(s) in the lateral loops too (r_φ = G_x C (r_x − v_x)).
    #[arg(long)]
    lateral: bool,
    /// Independent CMA-ES starts (the first from the given controller).
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u64).range(1..=64))]
    starts: u64,
    /// Function evaluations per start.
    #[arg(long, default_value_t = 600, value_parser = clap::value_parser!(u64).range(10..=1_000_000))]
    evaluations: u64,
    /// Largest σ̄(K S) above 200 Hz, as a multiple of the starting controller's.
    #[arg(long, default_value_t = 2.0, value_parser = levsim_cli::f64_in(0.0, false, 1e6, "effort ratio"))]
    max_effort: f64,
    /// The margins are counted as fractions of these targets (input, all outputs at once).
    #[arg(long, default_value_t = 0.7, value_parser = levsim_cli::f64_in(0.0, false, 10.0, "target"))]
    target_input: f64,
    #[arg(long, default_value_t = 0.4, value_parser = levsim_cli::f64_in(0.0, false, 10.0, "target"))]
    target_output: f64,
    /// Frequency points of the tuning grid (the report recomputes on `levsim margins`'s).
    #[arg(long, default_value_t = 300, value_parser = clap::value_parser!(u64).range(20..=100_000))]
    points: u64,
    /// Judge the --controller-config (any controller file, a state-space law included) on the
    /// plant set, beside the reference, and tune nothing.
    #[arg(long, conflicts_with_all = ["output", "plots", "stable", "lateral"])]
    evaluate: bool,
    /// The tuned controller file (TOML).
    #[arg(long, short, value_name = "FILE", required_unless_present = "evaluate")]
    output: Option<PathBuf>,
    /// Also the report as JSON.
    #[arg(long, value_name = "FILE")]
    report: Option<PathBuf>,
    /// Margins figures (Nyquist with the disks, Bode, σ̄(S), σ̄(T)) of the start and of the tuned
    /// controller, in DIR/before and DIR/after.
    #[arg(long, value_name = "DIR")]
    plots: Option<PathBuf>,
}

/// The nominal carrier-level margins of `levsim margins` and the law's poles.
#[derive(serde::Serialize)]
struct Verified {
    input_margin: f64,
    output_margin: f64,
    spectral_radius: f64,
    poles: PoleSummary,
}

/// Runs `levsim tune`.
pub fn run(args: &TuneArgs) -> Result<()> {
    let (params, spec) = plant_set_spec(args)?;
    let start = ControllerConfig::load(args.controller_config.as_deref())?;
    let sys = CoupledSystem::new(&params)?;
    start.check_sampling(sys.ts)?;
    eprintln!(
        "levsim tune: building the nominal plant and {}…",
        spec.source
    );
    let plants = PlantSet::new(&params, &spec)?;
    for (i, why) in &plants.rejected {
        eprintln!("levsim tune: draw {i} left out: {why}");
    }
    if args.evaluate {
        return evaluate(args, &start, &plants, sys.ts);
    }
    if start.state_space.is_some() {
        anyhow::bail!(
            "levsim tune tunes the reference structure, and {} holds a [state_space] law; `levsim tune --evaluate --controller-config {0}` judges it on the plant set",
            args.controller_config.as_deref().unwrap_or(std::path::Path::new("?")).display()
        );
    }
    let Some(output) = &args.output else {
        anyhow::bail!("levsim tune needs --output FILE for the tuned controller");
    };
    let e0 = plants.evaluate(&start.loops);
    let effort0 = e0.effort;
    let opts = TuneOptions {
        goal: Goal {
            target_input: args.target_input,
            target_output: args.target_output,
            max_effort: args.max_effort * effort0,
            // the slowest closed-loop mode no slower than the start's (unless it is unstable)
            max_radius: if e0.spectral_radius < 1.0 {
                e0.spectral_radius
            } else {
                1.0 - 1e-9
            },
        },
        stable: args.stable,
        lateral: args.lateral,
        starts: args.starts as usize,
        evaluations: args.evaluations as usize,
        seed: args.seed,
        step: 0.3,
    };
    let bar = indicatif::ProgressBar::new(args.starts * args.evaluations);
    let t0 = std::time::Instant::now();
    let r = tune::tune(&start, &plants, &opts, &|| bar.inc(1))?;
    bar.finish_and_clear();
    let wall_s = t0.elapsed().as_secs_f64();
    write_controller(output, &r, &spec.source)?;
    let a = levsim_analysis::analyse(
        &sys,
        &MimoController::new(&start.loops, sys.ts),
        None,
        false,
    );
    let verify = |c: &ControllerConfig, dir: Option<PathBuf>| -> Result<Verified> {
        let k = MimoController::from_config(c, sys.ts)?;
        let m = margins::margins(&a.plant, &a.ft, &k, 0.0, Grid::default());
        if let Some(d) = dir {
            levsim_plot::margins::figures(&a, &k, &m, &d)?;
        }
        Ok(Verified {
            input_margin: m.input.multi_loop.disk_margin,
            output_margin: m.output.multi_loop.disk_margin,
            spectral_radius: m.spectral_radius,
            poles: PoleSummary::of(&k, sys.ts),
        })
    };
    let before = verify(&start, args.plots.as_ref().map(|d| d.join("before")))?;
    let after = verify(&r.controller, args.plots.as_ref().map(|d| d.join("after")))?;
    let pip = parity_interlacing(&a.plant);
    emit(&summary(&r, &before, &after, effort0, wall_s));
    emit(&format!(
        "strong stabilization (parity interlacing on the sampled plant u → ζ, feedthrough included): real blocking zeros in |z| ≥ 1: {:?} and ∞; real unstable poles: {:?}; {}\n",
        pip.blocking_zeros,
        pip.unstable_real_poles,
        if pip.satisfied {
            "satisfied: a stable controller can stabilize it"
        } else {
            "violated: no stable controller stabilizes it"
        }
    ));
    if let Some(path) = &args.report {
        let doc = serde_json::json!({
            "tuning": r,
            "nominal_before": before,
            "nominal_after": after,
            "effort_start": effort0,
            "parity_interlacing": pip,
            "wall_s": wall_s,
        });
        std::fs::write(path, serde_json::to_vec_pretty(&doc)?)
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    Ok(())
}

/// The plant and which draws make the set: the first draws of the plant TOML's
/// `[uncertainty]` (or the default tolerances), or the worst samples of a study.
fn plant_set_spec(args: &TuneArgs) -> Result<(Params, PlantSetSpec)> {
    let points = args.points as usize;
    if let Some(path) = &args.worst_of {
        let text = levsim_base::files::read_text(path, 1 << 30)
            .with_context(|| format!("cannot read {}", path.display()))?;
        let study: StudyResult = serde_json::from_str(&text).map_err(|e| {
            anyhow::anyhow!("{} is not a `levsim robust` result ({e})", path.display())
        })?;
        let params = Params::from_toml_str(&study.config.plant_toml, &path.display().to_string())?;
        let spec = PlantSetSpec::worst_of(&study, args.samples as usize, points);
        return Ok((params, spec));
    }
    let params = Params::load(args.config.as_deref())?;
    let uncertainty = if params.uncertainty.is_empty() {
        uncertainty::default_tolerances()
    } else {
        params.uncertainty.clone()
    };
    let spec = PlantSetSpec::first(args.samples, args.seed, &uncertainty, points);
    Ok((params, spec))
}

/// `levsim tune --evaluate`: the controller and the reference on the plant set.
fn evaluate(args: &TuneArgs, cfg: &ControllerConfig, plants: &PlantSet, ts: f64) -> Result<()> {
    let k = MimoController::from_config(cfg, ts)?;
    let e = plants.evaluate_controller(&k)?;
    let reference = plants.evaluate(&ControllerConfig::default().loops);
    let name = args
        .controller_config
        .as_deref()
        .map_or("the reference".to_string(), |p| p.display().to_string());
    let mut s = format!("{name} on {} plants (nominal + draws):\n", plants.len());
    let _ = writeln!(
        s,
        "  worst input disk margin {:.4}, worst all-outputs disk margin {:.4} (lower bounds)",
        e.input_margin, e.output_margin
    );
    let _ = writeln!(
        s,
        "  largest closed-loop spectral radius {:.7}; σ̄(K S) above 200 Hz {:.4} ({:.2} × the reference's {:.4})",
        e.spectral_radius,
        e.effort,
        e.effort / reference.effort,
        reference.effort
    );
    emit(&s);
    if let Some(path) = &args.report {
        let doc =
            serde_json::json!({ "evaluation": e, "reference": reference, "plants": plants.len() });
        std::fs::write(path, serde_json::to_vec_pretty(&doc)?)
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    Ok(())
}

fn write_controller(path: &PathBuf, r: &TuneResult, source: &str) -> Result<()> {
    let text = format!(
        "# levsim tune: {} plants (the nominal and {source}), {} starts × {} evaluations, seed {}{}\n# worst over the set: input disk margin {:.3}, all outputs {:.3}, σ̄(KS) above 200 Hz {:.3}, closed-loop radius {:.7}\n{}",
        r.plants,
        r.options.starts,
        r.options.evaluations,
        r.options.seed,
        if r.options.stable { ", --stable" } else { "" },
        r.after.input_margin,
        r.after.output_margin,
        r.after.effort,
        r.after.spectral_radius,
        toml::to_string(&r.controller).context("cannot write the controller file")?
    );
    std::fs::write(path, text).with_context(|| format!("cannot write {}", path.display()))
}

fn summary(
    r: &TuneResult,
    before: &Verified,
    after: &Verified,
    effort0: f64,
    wall_s: f64,
) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "tuned on {} plants (nominal + draws) in {wall_s:.0} s; objective {:.3} → {:.3}",
        r.plants, r.before_objective, r.after_objective
    );
    let _ = writeln!(s, "{:<44} {:>10} {:>10}", "", "start", "tuned");
    let row = |s: &mut String, name: &str, a: f64, b: f64| {
        let _ = writeln!(s, "{name:<44} {a:>10.4} {b:>10.4}");
    };
    row(
        &mut s,
        "worst input disk margin over the set",
        r.before.input_margin,
        r.after.input_margin,
    );
    row(
        &mut s,
        "worst all-outputs disk margin over the set",
        r.before.output_margin,
        r.after.output_margin,
    );
    let _ = writeln!(
        s,
        "{:<44} {:>10.7} {:>10.7}",
        "largest closed-loop spectral radius", r.before.spectral_radius, r.after.spectral_radius
    );
    row(
        &mut s,
        "σ̄(K S) above 200 Hz / the start's",
        r.before.effort / effort0,
        r.after.effort / effort0,
    );
    row(
        &mut s,
        "nominal input disk margin (levsim margins)",
        before.input_margin,
        after.input_margin,
    );
    row(
        &mut s,
        "nominal all-outputs disk margin (lower bound)",
        before.output_margin,
        after.output_margin,
    );
    let _ = writeln!(
        s,
        "{:<44} {:>10.7} {:>10.7}",
        "largest controller pole |z|", before.poles.spectral_radius, after.poles.spectral_radius
    );
    let _ = writeln!(
        s,
        "controller: {} (every pole inside the unit circle: {})",
        if after.poles.stable {
            "stable"
        } else {
            "unstable"
        },
        after.poles.stable
    );
    let p = &r.parameters;
    if let Some([z, pl]) = p.lateral {
        let _ = writeln!(
            s,
            "lateral compensator: zero {z:.4} rad/s, pole {pl:.4} rad/s"
        );
    }
    let _ = writeln!(
        s,
        "parameters: K_z {:.4}, z corner {:.2} rad/s, K_tilt {:.4}, tilt corner {:.3} rad/s, notch {:.4} rad/s (ζ {:.4}/{:.4}), tilt zero {:.4}, tilt pole {:+.4} rad/s, G_x {:.4}",
        p.k_z, p.z_corner_rad_s, p.k_tilt, p.tilt_corner_rad_s, p.notch_rad_s, p.notch_zero_damping, p.notch_pole_damping, p.tilt_zero_rad_s, p.tilt_pole_rad_s, p.g_x
    );
    s
}

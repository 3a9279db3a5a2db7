//! `policy analyze`: the paper's diagnostics of the learned frame on
//! held-out episodes, world frame against the motion-centric frame.
//!
//! * Table 3: per task, the concentration of the demonstrated actions
//!   (per arm and step the 6-vector `[Δx, Δr]` in training units) in the
//!   world frame and in the learned frame (`[R_tᵀΔx, R_tᵀΔr]`): covariance
//!   trace, average pairwise distance, the variance share of the top three
//!   principal components and the effective rank (exp of the entropy of
//!   the normalised eigenvalues, Roy & Vetterli 2007).
//! * Table 4: per task, the minimum unsigned angle between the
//!   demonstrated tool displacement (steps moving ≥ 1 mm) and the three
//!   axes of the learned frame, next to the same for the world axes.
//! * Appendix C: mean gates per task (heatmaps).
//! * Appendix D: the dominant MCF axis of the predicted translation over
//!   one episode.
//!
//! "World frame" is the frame the checkpoint's deltas are in: the robot
//! base, or the tool frame for a checkpoint trained with
//! `action_frame = "tool"`.

use std::path::Path;

use candle_core::{Device, Tensor};
use mcf_proto::Observation;
use nalgebra::{DMatrix, Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use crate::PolicyError;
use crate::data::LoadedEpisode;
use crate::features::{Kinematics, translation};
use crate::runner::PolicyRunner;

/// Table 3's four numbers for one point set.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Concentration {
    /// tr(Σ).
    pub covariance_trace: f64,
    /// Mean ‖xᵢ − xⱼ‖ over pairs (of at most 400 evenly spaced points).
    pub average_pairwise_distance: f64,
    /// Σ top-3 eigenvalues / Σ eigenvalues.
    pub pca_top3_explained: f64,
    /// exp(−Σ pᵢ ln pᵢ), pᵢ = λᵢ / Σλ.
    pub effective_rank: f64,
}

/// Concentration of the rows of `points` (each of the same length).
pub fn concentration(points: &[Vec<f64>]) -> Concentration {
    let n = points.len();
    let d = points.first().map_or(0, Vec::len);
    if n < 2 || d == 0 {
        return Concentration::default();
    }
    let x = DMatrix::from_fn(n, d, |i, j| points[i][j]);
    let mean = x.row_mean();
    let centred = DMatrix::from_fn(n, d, |i, j| x[(i, j)] - mean[j]);
    let cov = centred.transpose() * &centred / (n as f64 - 1.0);
    let mut eig: Vec<f64> = cov
        .clone()
        .symmetric_eigen()
        .eigenvalues
        .iter()
        .map(|v| v.max(0.0))
        .collect();
    eig.sort_by(|a, b| b.total_cmp(a));
    let total: f64 = eig.iter().sum();
    let entropy: f64 = eig
        .iter()
        .filter(|&&l| l > 0.0 && total > 0.0)
        .map(|l| {
            let p = l / total;
            -p * p.ln()
        })
        .sum();
    let stride = n.div_ceil(400).max(1);
    let sample: Vec<&Vec<f64>> = points.iter().step_by(stride).collect();
    let (mut sum, mut pairs) = (0.0, 0usize);
    for i in 0..sample.len() {
        for j in i + 1..sample.len() {
            sum += sample[i]
                .iter()
                .zip(sample[j])
                .map(|(a, b)| (a - b).powi(2))
                .sum::<f64>()
                .sqrt();
            pairs += 1;
        }
    }
    Concentration {
        covariance_trace: cov.trace(),
        average_pairwise_distance: sum / pairs.max(1) as f64,
        pca_top3_explained: if total > 0.0 {
            eig.iter().take(3).sum::<f64>() / total
        } else {
            0.0
        },
        effective_rank: entropy.exp(),
    }
}

/// Minimum unsigned angle (degrees) between `direction` and the columns of `frame`.
pub fn min_axis_angle_deg(frame: &Matrix3<f64>, direction: &Vector3<f64>) -> f64 {
    let d = direction.normalize();
    (0..3)
        .map(|j| frame.column(j).dot(&d).abs().clamp(0.0, 1.0).acos().to_degrees())
        .fold(f64::MAX, f64::min)
}

/// The diagnostics of one task.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TaskDiagnostics {
    /// Instruction.
    pub task: String,
    /// Episodes and steps used.
    pub episodes: usize,
    /// Per-arm action steps used.
    pub points: usize,
    /// Table 3, world frame.
    pub world: Concentration,
    /// Table 3, learned frame.
    pub mcf: Concentration,
    /// Table 4: mean and std of the minimum axis angle, learned frame, °.
    pub mcf_angle_deg: (f64, f64),
    /// Table 4 for the world axes, °.
    pub world_angle_deg: (f64, f64),
    /// Mean translation gates (empty without prototypes).
    pub translation_gates: Vec<f64>,
    /// Mean rotation gates.
    pub rotation_gates: Vec<f64>,
}

/// Per arm: its name and the dominant axis (0, 1, 2) per step.
pub type AxisStrips = Vec<(String, Vec<u8>)>;

/// `policy analyze`'s result.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Analysis {
    /// Head of the checkpoint.
    pub head: String,
    /// Per task.
    pub tasks: Vec<TaskDiagnostics>,
    /// The episode of the appendix-D figure and its dominant axis per arm.
    pub axis_episode: Option<(String, AxisStrips)>,
}

fn mean_std(v: &[f64]) -> (f64, f64) {
    if v.is_empty() {
        return (0.0, 0.0);
    }
    let m = v.iter().sum::<f64>() / v.len() as f64;
    let var = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64;
    (m, var.sqrt())
}

/// Run the diagnostics of `runner` on `episodes`.
pub fn analyze(runner: &PolicyRunner, episodes: &[LoadedEpisode]) -> Result<Analysis, PolicyError> {
    let spec = runner.spec();
    let kin = Kinematics::new(spec)?;
    let stats = &runner.meta().stats;
    let arms = spec.arms.len();
    let mut tasks: Vec<String> = episodes.iter().map(|e| e.task.clone()).collect();
    tasks.sort();
    tasks.dedup();
    let mut out = Vec::new();
    let mut axis_episode = None;
    for task in &tasks {
        let (mut world, mut local) = (Vec::new(), Vec::new());
        let (mut mcf_angles, mut world_angles) = (Vec::new(), Vec::new());
        let (mut gx, mut gr, mut gates_n) = (Vec::<f64>::new(), Vec::<f64>::new(), 0usize);
        let mine: Vec<&LoadedEpisode> = episodes.iter().filter(|e| &e.task == task).collect();
        for e in &mine {
            // The motion achieved, in the frame the head predicts in (the
            // base frame, or the tool frame for a tool-frame checkpoint):
            // the learned frame R_t is expressed in it.
            let labels = e.labels_in(crate::data::ActionLabels::Achieved, spec.action_frame)?;
            let actions = &labels.first;
            let t_len = actions.len();
            if t_len == 0 {
                continue;
            }
            let mut states = Vec::new();
            for s in &e.steps[..t_len] {
                let mut v = s.state_vector(&kin);
                stats.normalise_state(&mut v);
                states.extend(v);
            }
            let index = spec.task_index(task)?;
            let obs = Observation {
                state: Tensor::from_vec(states, (t_len, spec.state_dim()), &Device::Cpu)?,
                task: Tensor::from_vec(vec![index; t_len], t_len, &Device::Cpu)?,
            };
            let head = runner.policy().forward(&obs)?;
            let frames = match &head.frames {
                Some(f) => Some(f.flatten_all()?.to_vec1::<f32>()?),
                None => None,
            };
            let gates = |g: &Option<Tensor>| -> Result<Option<(Vec<f32>, usize)>, PolicyError> {
                match g {
                    Some(g) => Ok(Some((g.flatten_all()?.to_vec1::<f32>()?, g.dim(3)?))),
                    None => Ok(None),
                }
            };
            let (tg, rg) = (gates(&head.translation_gates)?, gates(&head.rotation_gates)?);
            let horizon = runner.meta().model.head.horizon;
            // (t, step, arm, dim), flat.
            let predicted = head.actions.flatten_all()?.to_vec1::<f32>()?;
            let dims = head.actions.dim(3)?;
            let mut strips: Vec<Vec<u8>> = vec![Vec::new(); arms];
            for (t, step) in actions.iter().enumerate() {
                for (arm, a) in step.iter().enumerate() {
                    let r = match &frames {
                        Some(f) => {
                            let o = (t * arms + arm) * 9;
                            Matrix3::from_fn(|i, j| f64::from(f[o + 3 * i + j]))
                        }
                        None => Matrix3::identity(),
                    };
                    let n = stats.normalise_action(arm, a);
                    let dx = Vector3::new(f64::from(n[0]), f64::from(n[1]), f64::from(n[2]));
                    let dr = Vector3::new(f64::from(n[3]), f64::from(n[4]), f64::from(n[5]));
                    world.push(vec![dx.x, dx.y, dx.z, dr.x, dr.y, dr.z]);
                    let (lx, lr) = (r.transpose() * dx, r.transpose() * dr);
                    local.push(vec![lx.x, lx.y, lx.z, lr.x, lr.y, lr.z]);
                    let motion = translation(a);
                    if motion.norm() >= 1e-3 {
                        mcf_angles.push(min_axis_angle_deg(&r, &motion));
                        world_angles.push(min_axis_angle_deg(&Matrix3::identity(), &motion));
                    }
                    for (g, acc) in [(&tg, &mut gx), (&rg, &mut gr)] {
                        if let Some((values, k)) = g {
                            if acc.is_empty() {
                                acc.resize(*k, 0.0);
                            }
                            // First chunk step: (t, 0, arm, :).
                            let o = ((t * horizon) * arms + arm) * k;
                            for (j, v) in values[o..o + k].iter().enumerate() {
                                acc[j] += f64::from(*v);
                            }
                        }
                    }
                    gates_n += 1;
                    // Appendix D: the axis carrying the predicted motion.
                    let o = (t * horizon * arms + arm) * dims;
                    let p = &predicted[o..o + 3];
                    let px = r.transpose() * Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
                    let dominant = (0..3).max_by(|&i, &j| px[i].abs().total_cmp(&px[j].abs())).unwrap_or(0);
                    strips[arm].push(dominant as u8);
                }
            }
            let longest = axis_episode
                .as_ref()
                .map_or(0, |(_, s): &(String, AxisStrips)| s.first().map_or(0, |x| x.1.len()));
            if strips.first().map_or(0, Vec::len) > longest {
                axis_episode = Some((
                    e.path.display().to_string(),
                    spec.arms.iter().cloned().zip(strips).collect(),
                ));
            }
        }
        let scale = |v: Vec<f64>| v.into_iter().map(|x| x / gates_n.max(1) as f64).collect();
        out.push(TaskDiagnostics {
            task: task.clone(),
            episodes: mine.len(),
            points: world.len(),
            world: concentration(&world),
            mcf: concentration(&local),
            mcf_angle_deg: mean_std(&mcf_angles),
            world_angle_deg: mean_std(&world_angles),
            translation_gates: scale(gx),
            rotation_gates: scale(gr),
        });
    }
    Ok(Analysis {
        head: runner.meta().model.head.kind.as_str().to_owned(),
        tasks: out,
        axis_episode,
    })
}

fn pm(v: &[f64]) -> String {
    let (m, s) = mean_std(v);
    format!("{m:.3} ± {s:.3}")
}

/// Markdown tables of an analysis (Table 3 as mean ± std over tasks).
pub fn markdown(a: &Analysis) -> String {
    let mut s = format!("Head: `{}`; {} task(s).\n\n", a.head, a.tasks.len());
    s += "| Metric | World (mean ± std) | MCF (mean ± std) | Relative change |\n|---|---|---|---|\n";
    type Get = fn(&Concentration) -> f64;
    let metrics: [(&str, Get); 4] = [
        ("Covariance trace", |c| c.covariance_trace),
        ("Average pairwise distance", |c| c.average_pairwise_distance),
        ("PCA top-3 explained variance", |c| c.pca_top3_explained),
        ("Effective rank", |c| c.effective_rank),
    ];
    for (name, get) in metrics {
        let w: Vec<f64> = a.tasks.iter().map(|t| get(&t.world)).collect();
        let m: Vec<f64> = a.tasks.iter().map(|t| get(&t.mcf)).collect();
        let (wm, _) = mean_std(&w);
        let (mm, _) = mean_std(&m);
        let change = if wm.abs() > 1e-12 {
            format!("{:+.1} %", 100.0 * (mm - wm) / wm)
        } else {
            "n/a".into()
        };
        s += &format!("| {name} | {} | {} | {change} |\n", pm(&w), pm(&m));
    }
    s += "\nMinimum angle between the demonstrated tool motion and the frame axes (°, mean ± std over steps):\n\n";
    s += "| Task | learned frame | world axes | arm steps |\n|---|---|---|---|\n";
    for t in &a.tasks {
        s += &format!(
            "| {} | {:.1} ± {:.1} | {:.1} ± {:.1} | {} |\n",
            t.task, t.mcf_angle_deg.0, t.mcf_angle_deg.1, t.world_angle_deg.0, t.world_angle_deg.1, t.points
        );
    }
    s
}

/// Write `analysis.md`, `analysis.json` and the figures into `dir`.
pub fn write(a: &Analysis, dir: &Path) -> Result<Vec<std::path::PathBuf>, PolicyError> {
    std::fs::create_dir_all(dir).map_err(|source| PolicyError::Io {
        path: dir.to_owned(),
        source,
    })?;
    let mut written = Vec::new();
    let mut put = |name: &str, text: String| -> Result<(), PolicyError> {
        let path = dir.join(name);
        std::fs::write(&path, text).map_err(|source| PolicyError::Io {
            path: path.clone(),
            source,
        })?;
        written.push(path);
        Ok(())
    };
    put("analysis.md", markdown(a))?;
    put("analysis.json", serde_json::to_string_pretty(a)?)?;
    let rows: Vec<String> = a.tasks.iter().map(|t| t.task.chars().take(18).collect()).collect();
    for (name, get) in [
        (
            "gates_translation.png",
            (|t: &TaskDiagnostics| t.translation_gates.clone()) as fn(&TaskDiagnostics) -> Vec<f64>,
        ),
        ("gates_rotation.png", |t: &TaskDiagnostics| t.rotation_gates.clone()),
    ] {
        let values: Vec<Vec<f64>> = a.tasks.iter().map(get).collect();
        if values.iter().all(|v| !v.is_empty()) {
            let path = dir.join(name);
            let which = if name.contains("translation") {
                "translation gates π^x"
            } else {
                "rotation gates π^r"
            };
            crate::plot::heatmap(&path, &format!("mean {which} per task"), &rows, &values)?;
            written.push(path);
        }
    }
    if let Some((episode, strips)) = &a.axis_episode {
        let path = dir.join("dominant_axis.png");
        let file = Path::new(episode)
            .file_name()
            .map_or_else(|| episode.clone(), |f| f.to_string_lossy().into_owned());
        crate::plot::axis_strips(&path, &format!("dominant MCF axis over time: {file}"), strips)?;
        written.push(path);
    }
    Ok(written)
}

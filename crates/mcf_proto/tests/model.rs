//! The network against independent formulas (nalgebra, hand arithmetic).
#![allow(clippy::unwrap_used, reason = "tests")]
#![allow(clippy::needless_range_loop, reason = "matrix indices read as in the formulas")]

use std::collections::HashMap;

use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use mcf_proto::{
    AdamW, AdamWConfig, HeadConfig, HeadKind, LrSchedule, ModelConfig, Observation, OrthoVariant, Policy, frame, init,
    loss,
};
use nalgebra::{Matrix3, Rotation3, Vector3};
use rand::{Rng, SeedableRng, rngs::SmallRng};

const DEV: Device = Device::Cpu;

fn t(values: &[f32], shape: &[usize]) -> Tensor {
    Tensor::from_vec(values.to_vec(), shape, &DEV).unwrap()
}

fn to_matrix(rows: &[Vec<f32>]) -> Matrix3<f64> {
    Matrix3::from_fn(|i, j| f64::from(rows[i][j]))
}

#[test]
fn gram_schmidt_follows_the_columns_convention() {
    let mut rng = SmallRng::seed_from_u64(7);
    let raw: Vec<f32> = (0..6 * 64).map(|_| rng.random_range(-2.0..2.0)).collect();
    let r = frame::rotation_from_6d(&t(&raw, &[64, 6]))
        .unwrap()
        .to_vec3::<f32>()
        .unwrap();
    for (n, rows) in r.iter().enumerate() {
        let m = to_matrix(rows);
        let x: Vec<f64> = raw[6 * n..6 * n + 6].iter().map(|&v| f64::from(v)).collect();
        let a1 = Vector3::new(x[0], x[1], x[2]);
        let a2 = Vector3::new(x[3], x[4], x[5]);
        // Independent construction of the expected axes.
        let b1 = a1.normalize();
        let b2 = (a2 - b1 * b1.dot(&a2)).normalize();
        let b3 = b1.cross(&b2);
        assert!((m.column(0) - b1).norm() < 1e-5, "first column is a1 normalised");
        assert!((m.column(1) - b2).norm() < 1e-5, "second column is a2 orthogonalised");
        assert!((m.column(2) - b3).norm() < 1e-5);
        assert!((m.transpose() * m - Matrix3::identity()).norm() < 1e-5, "orthonormal");
        assert!((m.determinant() - 1.0).abs() < 1e-5, "a rotation, not a reflection");
        // The second input's component along the first axis is discarded:
        // a2 lies in the plane of the first two columns.
        assert!(a2.dot(&m.column(2)).abs() < 1e-4 * a2.norm().max(1.0));
    }
}

#[test]
fn geodesic_cos_is_the_cosine_of_the_relative_angle() {
    let mut rng = SmallRng::seed_from_u64(3);
    for _ in 0..20 {
        let axis_a = Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        );
        let axis_b = Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        );
        let ra = Rotation3::new(axis_a);
        let rb = Rotation3::new(axis_b);
        let flat = |r: &Rotation3<f64>| -> Vec<f32> {
            (0..3)
                .flat_map(|i| (0..3).map(move |j| (i, j)))
                .map(|(i, j)| r[(i, j)] as f32)
                .collect()
        };
        let got = frame::geodesic_cos(&t(&flat(&ra), &[3, 3]), &t(&flat(&rb), &[3, 3]))
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        let want = (ra * rb.inverse()).angle().cos();
        assert!((f64::from(got) - want).abs() < 1e-5, "{got} vs {want}");
    }
}

/// A head whose weights are set by hand, so its output can be computed
/// independently: zero weights, chosen biases.
fn hand_head(kind: HeadKind) -> (HeadConfig, HashMap<String, Tensor>) {
    let cfg = HeadConfig {
        kind,
        arms: 2,
        horizon: 2,
        translation_prototypes: 3,
        rotation_prototypes: 2,
        latent_dim: 2,
        frame_hidden: 4,
        rest_dims: 1,
        ortho_variant: OrthoVariant::PerPrototype,
        lambda_ortho: 0.1,
        lambda_smooth: 0.1,
    };
    let f = 5;
    let zeros = |out: usize, inp: usize| Tensor::zeros((out, inp), DType::F32, &DEV).unwrap();
    let mut m = HashMap::new();
    let (hz, arms, d) = (cfg.horizon, cfg.arms, cfg.latent_dim);
    m.insert("frame.hidden.weight".into(), zeros(4, f));
    m.insert("frame.hidden.bias".into(), t(&[0.0; 4], &[4]));
    m.insert("frame.out.weight".into(), zeros(arms * 6, 4));
    // 6D inputs (added to the identity offset): arm 0 rotated, arm 1 another.
    m.insert(
        "frame.out.bias".into(),
        t(&[-1.0, 1.0, 0.0, -1.0, -1.0, 0.5, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0], &[12]),
    );
    for (name, k) in [("translation", 3), ("rotation", 2)] {
        m.insert(format!("{name}.gates.weight"), zeros(hz * arms * k, f));
        let logits: Vec<f32> = (0..hz * arms * k).map(|i| (i as f32 * 0.37).sin()).collect();
        m.insert(format!("{name}.gates.bias"), t(&logits, &[hz * arms * k]));
        m.insert(format!("{name}.scales.weight"), zeros(hz * arms * d, f));
        let z: Vec<f32> = (0..hz * arms * d).map(|i| (i as f32 * 0.91).cos()).collect();
        m.insert(format!("{name}.scales.bias"), t(&z, &[hz * arms * d]));
        let b: Vec<f32> = (0..k * 3 * d).map(|i| (i as f32 * 1.3 + 0.2).sin()).collect();
        m.insert(format!("{name}.dictionary"), t(&b, &[k, 3, d]));
    }
    m.insert("rest.weight".into(), zeros(hz * arms, f));
    m.insert("rest.bias".into(), t(&[0.1, 0.2, 0.3, 0.4], &[4]));
    (cfg, m)
}

fn softmax(x: &[f64]) -> Vec<f64> {
    let mx = x.iter().copied().fold(f64::MIN, f64::max);
    let e: Vec<f64> = x.iter().map(|v| (v - mx).exp()).collect();
    let s: f64 = e.iter().sum();
    e.iter().map(|v| v / s).collect()
}

#[test]
fn prototype_composition_in_the_frame_matches_the_paper_formula() {
    for kind in [HeadKind::McfProto, HeadKind::WorldProto] {
        let (cfg, tensors) = hand_head(kind);
        let vb = VarBuilder::from_tensors(tensors.clone(), DType::F32, &DEV);
        let head = mcf_proto::ActionHead::new(&cfg, 5, vb).unwrap();
        let h = Tensor::ones((1, 5), DType::F32, &DEV).unwrap();
        let out = head.forward(&h).unwrap();
        let actions = out.actions.to_vec3::<f32>().map(|_| ()).err(); // 4-D: use get
        assert!(actions.is_some());
        let a = out.actions.get(0).unwrap().to_vec3::<f32>().unwrap(); // [H][A][7]
        let bias = |name: &str| tensors[name].to_vec1::<f32>().unwrap();
        let frames_bias = bias("frame.out.bias");
        for step in 0..cfg.horizon {
            for arm in 0..cfg.arms {
                let r = if kind.has_frame() {
                    let x: Vec<f64> = (0..6)
                        .map(|i| f64::from(frames_bias[arm * 6 + i]) + [1.0, 0.0, 0.0, 0.0, 1.0, 0.0][i])
                        .collect();
                    let a1 = Vector3::new(x[0], x[1], x[2]).normalize();
                    let a2 = Vector3::new(x[3], x[4], x[5]);
                    let b2 = (a2 - a1 * a1.dot(&a2)).normalize();
                    Matrix3::from_columns(&[a1, b2, a1.cross(&b2)])
                } else {
                    Matrix3::identity()
                };
                for (name, k, offset) in [("translation", 3usize, 0usize), ("rotation", 2, 3)] {
                    let d = cfg.latent_dim;
                    let logits = bias(&format!("{name}.gates.bias"));
                    let row = (step * cfg.arms + arm) * k;
                    let pi = softmax(&logits[row..row + k].iter().map(|&v| f64::from(v)).collect::<Vec<_>>());
                    let zb = bias(&format!("{name}.scales.bias"));
                    let z: Vec<f64> = (0..d).map(|j| f64::from(zb[(step * cfg.arms + arm) * d + j])).collect();
                    let b = tensors[&format!("{name}.dictionary")]
                        .flatten_all()
                        .unwrap()
                        .to_vec1::<f32>()
                        .unwrap();
                    let mut local = Vector3::zeros();
                    for (kk, p) in pi.iter().enumerate() {
                        for i in 0..3 {
                            for j in 0..d {
                                local[i] += p * f64::from(b[kk * 3 * d + i * d + j]) * z[j];
                            }
                        }
                    }
                    let want = r * local;
                    for i in 0..3 {
                        let got = f64::from(a[step][arm][offset + i]);
                        assert!(
                            (got - want[i]).abs() < 1e-5,
                            "{kind:?} {name} step {step} arm {arm}: {got} vs {}",
                            want[i]
                        );
                    }
                }
                let rest = bias("rest.bias");
                assert!((a[step][arm][6] - rest[step * cfg.arms + arm]).abs() < 1e-6);
            }
        }
        let gates = out
            .translation_gates
            .unwrap()
            .sum(3)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        assert!(gates.iter().all(|g| (g - 1.0).abs() < 1e-5), "gates are distributions");
        let telemetry = out.frames.is_some();
        assert_eq!(telemetry, kind.has_frame());
    }
}

fn small_config(kind: HeadKind) -> ModelConfig {
    ModelConfig {
        state_dim: 10,
        tasks: 3,
        task_embedding_dim: 4,
        hidden: vec![32, 32],
        head: HeadConfig {
            horizon: 3,
            ..HeadConfig::paper(kind, 2)
        },
    }
}

fn build(kind: HeadKind, seed: u64) -> (VarMap, Policy) {
    let varmap = VarMap::new();
    let vb = VarBuilder::from_varmap(&varmap, DType::F32, &DEV);
    let policy = Policy::new(&small_config(kind), vb).unwrap();
    init::reseed(&varmap, seed).unwrap();
    (varmap, policy)
}

/// A learnable synthetic task: targets are a fixed function of the state.
fn batch(rng: &mut SmallRng, pairs: usize) -> (Observation, Tensor) {
    let n = 2 * pairs;
    let state: Vec<f32> = (0..n * 10).map(|_| rng.random_range(-1.0..1.0)).collect();
    let task: Vec<u32> = (0..n).map(|_| rng.random_range(0..3)).collect();
    let mut target = Vec::with_capacity(n * 3 * 2 * 7);
    for s in 0..n {
        for step in 0..3 {
            for arm in 0..2 {
                for d in 0..7 {
                    let x = state[s * 10 + (d + arm + step) % 10];
                    target.push(0.5 * x + 0.1 * task[s] as f32);
                }
            }
        }
    }
    (
        Observation {
            state: t(&state, &[n, 10]),
            task: Tensor::from_vec(task, n, &DEV).unwrap(),
        },
        t(&target, &[n, 3, 2, 7]),
    )
}

fn var_values(varmap: &VarMap) -> Vec<(String, Vec<f32>)> {
    let data = varmap.data().lock().unwrap();
    let mut out: Vec<(String, Vec<f32>)> = data
        .iter()
        .map(|(k, v)| {
            (
                k.clone(),
                v.as_tensor().flatten_all().unwrap().to_vec1::<f32>().unwrap(),
            )
        })
        .collect();
    out.sort_by(|a, b| a.0.cmp(&b.0));
    out
}

#[test]
fn every_head_trains_and_every_weight_gets_a_gradient() {
    for kind in HeadKind::ALL {
        let (varmap, policy) = build(kind, 11);
        let mut rng = SmallRng::seed_from_u64(5);
        let mut opt = AdamW::new(&varmap, AdamWConfig::default()).unwrap();
        let (obs, target) = batch(&mut rng, 32);
        let first = policy.loss(&obs, &target).unwrap();
        let grads = first.total.backward().unwrap();
        for (name, var) in varmap.data().lock().unwrap().iter() {
            let g = grads.get(var.as_tensor());
            assert!(g.is_some(), "{kind:?}: `{name}` gets no gradient");
        }
        let mut last = first.action;
        for _ in 0..150 {
            let (obs, target) = batch(&mut rng, 32);
            let terms = policy.loss(&obs, &target).unwrap();
            let grads = terms.total.backward().unwrap();
            opt.step(&grads, 3e-3).unwrap();
            last = terms.action;
        }
        assert!(last < 0.6 * first.action, "{kind:?}: loss {} → {last}", first.action);
        if kind.has_prototypes() {
            assert!(first.ortho > 0.0);
        }
    }
}

#[test]
fn same_seed_same_weights_other_seed_other_weights() {
    let (a, _) = build(HeadKind::Full, 42);
    let (b, _) = build(HeadKind::Full, 42);
    let (c, _) = build(HeadKind::Full, 43);
    assert_eq!(var_values(&a), var_values(&b));
    assert_ne!(var_values(&a), var_values(&c));
}

#[test]
fn resumed_optimiser_continues_bit_identically() {
    let run = |split: Option<usize>| {
        let (varmap, policy) = build(HeadKind::Full, 1);
        let mut opt = AdamW::new(&varmap, AdamWConfig::default()).unwrap();
        let mut rng = SmallRng::seed_from_u64(9);
        let batches: Vec<_> = (0..10).map(|_| batch(&mut rng, 8)).collect();
        let mut policy = policy;
        let mut varmap = varmap;
        for (i, (obs, target)) in batches.iter().enumerate() {
            if split == Some(i) {
                // Save weights + moments, rebuild everything from them.
                let weights: HashMap<String, Tensor> = varmap
                    .data()
                    .lock()
                    .unwrap()
                    .iter()
                    .map(|(k, v)| (k.clone(), v.as_tensor().copy().unwrap()))
                    .collect();
                let state = opt.state_tensors().unwrap();
                let steps = opt.steps_done();
                let (fresh_map, fresh_policy) = build(HeadKind::Full, 999);
                for (k, v) in &weights {
                    fresh_map.data().lock().unwrap()[k].set(v).unwrap();
                }
                let mut fresh_opt = AdamW::new(&fresh_map, AdamWConfig::default()).unwrap();
                fresh_opt.load_state(&state, steps).unwrap();
                varmap = fresh_map;
                policy = fresh_policy;
                opt = fresh_opt;
            }
            let terms = policy.loss(obs, target).unwrap();
            opt.step(&terms.total.backward().unwrap(), 1e-3).unwrap();
        }
        var_values(&varmap)
    };
    assert_eq!(run(None), run(Some(5)));
}

#[test]
fn adamw_first_step_matches_hand_arithmetic() {
    // One scalar weight w = 2, loss = 3 w → grad 3. First AdamW step:
    // m̂ = 3, v̂ = 9, w ← w (1 − lr λ) − lr · 3 / (3 + ε).
    let varmap = VarMap::new();
    let vb = VarBuilder::from_varmap(&varmap, DType::F32, &DEV);
    let w = vb.get_with_hints(1, "w", candle_nn::Init::Const(2.0)).unwrap();
    let cfg = AdamWConfig {
        weight_decay: 0.1,
        ..AdamWConfig::default()
    };
    let mut opt = AdamW::new(&varmap, cfg).unwrap();
    let grads = (&w * 3.0).unwrap().sum_all().unwrap().backward().unwrap();
    opt.step(&grads, 0.01).unwrap();
    let got = varmap.all_vars()[0].as_tensor().to_vec1::<f32>().unwrap()[0];
    let want = 2.0 * (1.0 - 0.01 * 0.1) - 0.01 * 3.0 / (3.0 + 1e-8);
    assert!((f64::from(got) - want).abs() < 1e-6, "{got} vs {want}");
}

#[test]
fn schedule_warms_up_then_decays_by_cosine() {
    let s = LrSchedule {
        base_lr: 1e-3,
        warmup_steps: 10,
        total_steps: 110,
        final_lr_ratio: 0.1,
    };
    assert!((s.lr(0) - 1e-4).abs() < 1e-12);
    assert!((s.lr(9) - 1e-3).abs() < 1e-12);
    assert!((s.lr(10) - 1e-3).abs() < 1e-12);
    assert!(
        (s.lr(60) - (1e-4 + 0.9e-3 * 0.5)).abs() < 1e-12,
        "half way down the cosine"
    );
    assert!((s.lr(110) - 1e-4).abs() < 1e-12);
    assert!((s.lr(500) - 1e-4).abs() < 1e-12, "stays at the floor");
}

#[test]
fn losses_match_hand_arithmetic() {
    // One arm, one step: errors e = pred − target.
    let pred = t(&[0.5, -1.0, 0.0, 0.2, -3.0, 0.0, 0.7], &[1, 1, 1, 7]);
    let target = t(&[0.0, 0.0, 0.25, 0.0, 0.0, 0.0, 0.2], &[1, 1, 1, 7]);
    let got = loss::action_loss(&pred, &target, 1.0)
        .unwrap()
        .to_scalar::<f32>()
        .unwrap();
    // L1 translation 0.5 + 1 + 0.25; SmoothL1 rotation 0.5·0.04 + (3 − 0.5) + 0; L1 gripper 0.5.
    let want = 1.75 + (0.02 + 2.5) + 0.5;
    assert!((f64::from(got) - want).abs() < 1e-6, "{got} vs {want}");

    // Orthogonal prototypes: per-prototype L_ortho is 0, stacked is not.
    let r = Rotation3::new(Vector3::new(0.3, -0.2, 0.9));
    let rm: Vec<f32> = (0..3)
        .flat_map(|i| (0..3).map(move |j| (i, j)))
        .map(|(i, j)| r[(i, j)] as f32)
        .collect();
    let dict = t(&[rm.clone(), rm.clone()].concat(), &[2, 3, 3]);
    let per = loss::ortho_loss(&dict, OrthoVariant::PerPrototype)
        .unwrap()
        .to_scalar::<f32>()
        .unwrap();
    let stacked = loss::ortho_loss(&dict, OrthoVariant::Stacked)
        .unwrap()
        .to_scalar::<f32>()
        .unwrap();
    assert!(per.abs() < 1e-10);
    // Σ_k B_kᵀB_k = 2 I → ‖2I − I‖² = 3.
    assert!((stacked - 3.0).abs() < 1e-5);
    // Scaled by 1/√2 each, the stack is a tight frame.
    let scaled = (&dict * std::f64::consts::FRAC_1_SQRT_2).unwrap();
    let stacked = loss::ortho_loss(&scaled, OrthoVariant::Stacked)
        .unwrap()
        .to_scalar::<f32>()
        .unwrap();
    assert!(stacked.abs() < 1e-5);
    let per = loss::ortho_loss(&scaled, OrthoVariant::PerPrototype)
        .unwrap()
        .to_scalar::<f32>()
        .unwrap();
    assert!(
        (per - 2.0 * 3.0 * 0.25).abs() < 1e-5,
        "each B_kᵀB_k = I/2: ‖−I/2‖² = 3/4 per prototype"
    );

    // L_smooth: zero for equal frames, 1 − cos θ for a rotation by θ.
    let ident = t(&[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0], &[1, 1, 3, 3]);
    let rot = Rotation3::from_axis_angle(&Vector3::z_axis(), 0.4);
    let rv: Vec<f32> = (0..3)
        .flat_map(|i| (0..3).map(move |j| (i, j)))
        .map(|(i, j)| rot[(i, j)] as f32)
        .collect();
    let rt = t(&rv, &[1, 1, 3, 3]);
    assert!(
        loss::smooth_loss(&ident, &ident)
            .unwrap()
            .to_scalar::<f32>()
            .unwrap()
            .abs()
            < 1e-7
    );
    let s = loss::smooth_loss(&rt, &ident).unwrap().to_scalar::<f32>().unwrap();
    assert!((f64::from(s) - (1.0 - 0.4_f64.cos())).abs() < 1e-6);
}

#[test]
fn misfitting_weights_and_inputs_are_errors_not_panics() {
    let (varmap, policy) = build(HeadKind::Full, 0);
    // A checkpoint of another shape: fewer prototypes.
    let tensors: HashMap<String, Tensor> = varmap
        .data()
        .lock()
        .unwrap()
        .iter()
        .map(|(k, v)| (k.clone(), v.as_tensor().clone()))
        .collect();
    let mut other = small_config(HeadKind::Full);
    other.head.translation_prototypes = 8;
    let err = Policy::new(&other, VarBuilder::from_tensors(tensors.clone(), DType::F32, &DEV)).unwrap_err();
    assert!(err.to_string().contains("shape"), "{err}");
    // A missing tensor.
    let mut missing = tensors;
    missing.remove("head.rest.bias");
    let err = Policy::new(
        &small_config(HeadKind::Full),
        VarBuilder::from_tensors(missing, DType::F32, &DEV),
    )
    .unwrap_err();
    assert!(err.to_string().contains("head.rest.bias"), "{err}");
    // A state vector of the wrong length.
    let obs = Observation {
        state: Tensor::zeros((2, 9), DType::F32, &DEV).unwrap(),
        task: Tensor::zeros(2, DType::U32, &DEV).unwrap(),
    };
    let err = policy.forward(&obs).unwrap_err();
    assert!(err.to_string().contains("9 values"), "{err}");
    // An odd training batch cannot hold pairs.
    let mut rng = SmallRng::seed_from_u64(1);
    let (obs, target) = batch(&mut rng, 2);
    let odd = Observation {
        state: obs.state.narrow(0, 0, 3).unwrap(),
        task: obs.task.narrow(0, 0, 3).unwrap(),
    };
    assert!(policy.loss(&odd, &target.narrow(0, 0, 3).unwrap()).is_err());
    // Nonsense configurations.
    let mut bad = small_config(HeadKind::Mlp);
    bad.head.horizon = 0;
    assert!(Policy::new(&bad, VarBuilder::zeros(DType::F32, &DEV)).is_err());
}

#[test]
fn telemetry_reports_frames_and_first_step_gates() {
    let (_, policy) = build(HeadKind::Full, 4);
    let mut rng = SmallRng::seed_from_u64(2);
    let (obs, _) = batch(&mut rng, 1);
    let out = policy.forward(&obs).unwrap();
    let tele = out.telemetry(1).unwrap();
    assert_eq!(tele.len(), 2);
    let frames = out.frames.as_ref().unwrap().get(1).unwrap().to_vec3::<f32>().unwrap();
    for (arm, t) in tele.iter().enumerate() {
        for i in 0..3 {
            for j in 0..3 {
                assert!((t.rotation[3 * i + j] - f64::from(frames[arm][i][j])).abs() < 1e-7);
            }
        }
        assert_eq!(t.translation_gates.len(), 16);
        assert!((t.rotation_gates.iter().sum::<f64>() - 1.0).abs() < 1e-5);
        assert!(t.dominant_axis < 3);
    }
    let (_, mlp) = build(HeadKind::Mlp, 4);
    let tele = mlp.forward(&obs).unwrap().telemetry(0).unwrap();
    assert_eq!(tele[0].rotation, [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]);
    assert!(tele[0].translation_gates.is_empty());
}

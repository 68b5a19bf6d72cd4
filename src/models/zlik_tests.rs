use super::*;
use crate::models::config::load_named;

fn tiny() -> ZlikConfig {
    ZlikConfig {
        channels: 8,
        out_channels: 6,
        command_dim: 2,
        history: 12,
        horizon: 5,
        seg_len: 4,
        router: 3,
        d_model: 8,
        d_ff: 16,
        heads: 2,
        e_layers: 3,
        dropout: 0.1,
        damage_dim: 4,
    }
}

#[test]
fn paper_config_has_the_reference_parameter_count() {
    let cfg = load_named("paper").map(|c| c.zlik).unwrap();
    let m = Zlik::new(&cfg, 0, &Device::cpu()).unwrap();
    // The authors' modules: encoder 4,262,912 + decoder 6,887,440 + embeddings 63,744.
    assert_eq!(m.num_params(), 11_214_096);
    let b = m.param_breakdown();
    assert_eq!((b.total, b.encoder, b.decoder), (11_214_096, 4_262_912, 6_887_440));
    let quick = load_named("quick").map(|c| c.zlik).unwrap();
    let q = Zlik::new(&quick, 0, &Device::cpu()).unwrap().num_params();
    assert!((700_000..800_000).contains(&q), "quick: {q}");
}

#[test]
fn forward_shapes_and_memories() {
    let cfg = tiny();
    assert_eq!(cfg.memory_segments(), vec![3, 3, 2, 1]);
    let dev = Device::cpu();
    let m = Zlik::new(&cfg, 1, &dev).unwrap();
    let mut rng = SplitMix64(2);
    let h = Tensor::randn(&[3, 12, 8], 1.0, &mut rng, &dev).unwrap();
    let u = Tensor::randn(&[3, 5, 2], 1.0, &mut rng, &dev).unwrap();
    let z = Tensor::randn(&[3, 4], 1.0, &mut rng, &dev).unwrap();
    let y = m.forward(&h, &u, &z, &Ctx::eval()).unwrap();
    assert_eq!(y.shape(), [3, 5, 6]);
    // The damage input changes the prediction (it is really conditioned on).
    let z2 = z.scale(-1.0).unwrap();
    let y2 = m.forward(&h, &u, &z2, &Ctx::eval()).unwrap();
    let diff: f32 = y.to_vec().unwrap().iter().zip(y2.to_vec().unwrap()).map(|(a, b)| (a - b).abs()).sum();
    assert!(diff > 1e-3, "z_x must change the forecast");
}

#[test]
fn tiny_model_learns_and_every_parameter_gets_a_gradient() {
    let cfg = tiny();
    let dev = Device::cpu();
    let m = Zlik::new(&cfg, 3, &dev).unwrap();
    let mut rng = SplitMix64(4);
    let h = Tensor::randn(&[16, 12, 8], 1.0, &mut rng, &dev).unwrap();
    let u = Tensor::randn(&[16, 5, 2], 1.0, &mut rng, &dev).unwrap();
    let z = Tensor::randn(&[16, 4], 1.0, &mut rng, &dev).unwrap();
    let target = Tensor::randn(&[16, 5, 6], 1.0, &mut rng, &dev).unwrap();
    let mut opt = crate::nn::AdamW::new(m.params(), 3e-3, 0.0).unwrap();
    opt.h.max_norm = 1.0;
    let mut losses = vec![];
    for step in 0..40 {
        opt.zero_grad();
        let loss = m.forward(&h, &u, &z, &Ctx::train(step)).unwrap().mse(&target).unwrap();
        loss.backward().unwrap();
        if step == 0 {
            for (i, p) in m.params().iter().enumerate() {
                let g = p.grad().unwrap_or_else(|| panic!("parameter {i} {:?} got no gradient", p.shape()));
                assert!(g.to_vec().unwrap().iter().all(|x| x.is_finite()));
            }
        }
        opt.step().unwrap();
        losses.push(loss.item().unwrap());
    }
    assert!(losses[39] < 0.8 * losses[0], "loss {} -> {}", losses[0], losses[39]);
}

/// Inference folds projections together (the sender's O into the receiver's K/V; the
/// cross-attention's Q and O into one memory's keys and values): the same forecast as
/// the recorded path, which runs every projection as written, within rounding. The folds
/// are remade when a weight changes.
#[test]
fn inference_folds_equal_the_recorded_path() {
    let cfg = tiny();
    let dev = Device::cpu();
    let m = Zlik::new(&cfg, 5, &dev).unwrap();
    let mut rng = SplitMix64(6);
    let k = 16;
    let h1 = Tensor::randn(&[1, 12, 8], 1.0, &mut rng, &dev).unwrap();
    let z1 = Tensor::randn(&[1, 4], 1.0, &mut rng, &dev).unwrap();
    let u = Tensor::randn(&[k, 5, 2], 1.0, &mut rng, &dev).unwrap();
    let (h, z) = (h1.expand(&[k, 12, 8]).unwrap(), z1.expand(&[k, 4]).unwrap());
    let compare = |what: &str| {
        // Recording (grad enabled, eval mode): no fold runs.
        let want = m.forward(&h, &u, &z, &Ctx::eval()).unwrap().to_vec().unwrap();
        let per_sample = crate::autograd::no_grad(|| m.forward(&h, &u, &z, &Ctx::eval())).unwrap();
        let shared = crate::autograd::no_grad(|| m.forward_shared(&h1, &u, &z1, &Ctx::eval())).unwrap();
        for (name, got) in [("per sample", per_sample), ("shared", shared)] {
            let got = got.to_vec().unwrap();
            let (i, err) = got
                .iter()
                .zip(&want)
                .map(|(g, w)| (g - w).abs() / (1.0 + w.abs()))
                .enumerate()
                .fold((0, 0.0f32), |a, (i, e)| if e > a.1 { (i, e) } else { a });
            assert!(err < 1e-5, "{what}, {name}: element {i}: {} vs {} (rel {err})", got[i], want[i]);
        }
    };
    compare("initial weights");
    let o = &m.decoder[1].tsa.sender.o.w;
    let changed: Vec<f32> = o.to_vec().unwrap().iter().map(|x| 1.5 * x + 0.01).collect();
    o.assign(&changed).unwrap();
    compare("after a sender weight changed");
}

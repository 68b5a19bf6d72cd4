//! The CPU backend gives the same bits at any thread count: a study's stages may run on
//! workers with any number of cores (README, "Running a study on a cluster"), and its
//! results must equal `zlik reproduce`'s. Each op runs in rayon pools of 1, 2 and 3
//! threads on shapes that take every parallel path (row blocks, one gemm on all
//! threads, batched products, big reductions).
use zlik::autograd::Tensor;
use zlik::Device;

fn pool(n: usize) -> rayon::ThreadPool {
    rayon::ThreadPoolBuilder::new().num_threads(n).stack_size(16 << 20).build().expect("pool")
}

fn values(n: usize, seed: u64) -> Vec<f32> {
    let mut r = zlik::rng::SplitMix64(seed);
    (0..n).map(|_| r.normal()).collect()
}

/// `f` in pools of 1, 2 and 3 threads; its named outputs must be equal bit for bit.
fn same_at_any_thread_count(what: &str, f: &(dyn Fn() -> Vec<(String, Vec<f32>)> + Sync)) {
    let one = pool(1).install(f);
    for n in [2, 3] {
        let other = pool(n).install(f);
        for ((name, a), (_, b)) in one.iter().zip(&other) {
            let diff = a.iter().zip(b).position(|(x, y)| x.to_bits() != y.to_bits());
            assert!(
                diff.is_none(),
                "{what}: {name} at {n} threads differs from 1 thread at element {diff:?}"
            );
        }
    }
}

#[test]
fn cpu_ops_are_bit_identical_at_any_thread_count() {
    let dev = Device::cpu();
    // (m, n, k): forward rows, a backward dX, dW with k up to B·D·L, batched products.
    for (m, n, k) in [(4096, 128, 128), (128, 128, 40960), (640, 96, 2048), (300, 64, 9000)] {
        let a = values(m * k, 1);
        let b = values(k * n, 2);
        let bias = values(n, 3);
        let linear = || {
            let x = Tensor::from_vec(a.clone(), &[m, k], &dev).unwrap();
            let w = Tensor::from_vec(b.clone(), &[n, k], &dev).unwrap();
            let bb = Tensor::from_vec(bias.clone(), &[n], &dev).unwrap();
            // dW-shaped: xᵀ·y with the long axis inside.
            let y = Tensor::from_vec(b.clone(), &[k, n], &dev).unwrap();
            let xt = Tensor::from_vec(a.clone(), &[k, m], &dev).unwrap();
            vec![
                ("x·wᵀ".to_string(), x.linear(&w, None).unwrap().to_vec().unwrap()),
                ("gelu(x·wᵀ + b)".to_string(), x.linear_gelu(&w, Some(&bb)).unwrap().to_vec().unwrap()),
                ("xᵀ·y".to_string(), xt.bmm(&y, true, false).unwrap().to_vec().unwrap()),
                ("Σ rows".to_string(), x.sum_to_shape(&[1, k]).unwrap().to_vec().unwrap()),
            ]
        };
        same_at_any_thread_count(&format!("matmuls and sums at m {m}, n {n}, k {k}"), &linear);
    }
    let (bsz, m, n, k) = (48, 96, 64, 80);
    let (a, b) = (values(bsz * m * k, 4), values(bsz * k * n, 5));
    let batched = || {
        let x = Tensor::from_vec(a.clone(), &[bsz, m, k], &dev).unwrap();
        let y = Tensor::from_vec(b.clone(), &[bsz, k, n], &dev).unwrap();
        vec![("x·y".to_string(), x.bmm(&y, false, false).unwrap().to_vec().unwrap())]
    };
    same_at_any_thread_count("batched matmul", &batched);
}

/// Every model kind at the quick config's sizes: a validation forward (batch 256, no
/// tape) and a training step's loss and gradients (batch 64, dropout on; ZLIK also at
/// an epoch's last, partial batch sizes).
#[test]
fn model_steps_are_bit_identical_at_any_thread_count() {
    use zlik::models::{Ctx, Model, ModelKind};
    use zlik::nn::Module;
    let cfg = zlik::models::config::load_named("quick").unwrap();
    let dev = Device::cpu();
    let (h, p, dz) = (cfg.zlik.history, cfg.zlik.horizon, cfg.zlik.damage_dim);
    for (kind, batch) in [
        (ModelKind::Zlik, 64),
        (ModelKind::Zlik, 7),
        (ModelKind::Zlik, 37),
        (ModelKind::Clean, 64),
        (ModelKind::Anycar, 64),
    ] {
        let step = || {
            let m = Model::build(kind, &cfg, 0, &dev).unwrap();
            let input = |b: usize, seed: u64| {
                let t =
                    |n: usize, shape: &[usize], s: u64| Tensor::from_vec(values(n, s), shape, &dev).unwrap();
                (
                    t(b * h * 8, &[b, h, 8], seed),
                    t(b * p * 2, &[b, p, 2], seed + 1),
                    t(b * dz, &[b, dz], seed + 2),
                )
            };
            let (hv, uv, zv) = input(256, 10);
            let val = zlik::autograd::no_grad(|| m.forward(&hv, &uv, Some(&zv), &Ctx::eval()));
            let mut out = vec![("validation forward".to_string(), val.unwrap().to_vec().unwrap())];
            let (ht, ut, zt) = input(batch, 20);
            let y = Tensor::from_vec(values(batch * p * 6, 30), &[batch, p, 6], &dev).unwrap();
            let loss = m.forward(&ht, &ut, Some(&zt), &Ctx::train(7)).unwrap().mse(&y).unwrap();
            out.push(("loss".to_string(), loss.to_vec().unwrap()));
            loss.backward().unwrap();
            for (name, t, _) in m.named_tensors() {
                if let Some(g) = t.grad() {
                    out.push((format!("∂loss/∂{name}"), g.to_vec().unwrap()));
                }
            }
            out
        };
        same_at_any_thread_count(&format!("{kind:?} step at batch {batch}"), &step);
    }
}

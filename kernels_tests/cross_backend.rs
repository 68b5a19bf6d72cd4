//! Every WGSL kernel against the CPU backend: each case runs forward and backward on
//! both devices (loss = Σ w∘f(inputs) with fixed random w) and compares the output and
//! the gradient of every input. Shapes include the awkward 1, 7, 33, 257.
use crate::common::*;
use zlik::autograd::BatchNormTensors;
use zlik::{Device, Result, Tensor};

type Op<'a> = dyn Fn(&[Tensor]) -> Result<Tensor> + 'a;

fn run(dev: &Device, inputs: &[(Vec<f32>, Vec<usize>)], f: &Op<'_>) -> (Vec<f32>, Vec<Vec<f32>>) {
    let ts: Vec<Tensor> = inputs
        .iter()
        .map(|(d, s)| {
            let t = tensor(d, s, dev);
            t.set_requires_grad(true);
            t
        })
        .collect();
    let y = f(&ts).expect("forward");
    let w = tensor(&randv(y.numel(), 99), y.shape(), dev);
    y.mul(&w).expect("mul").sum_all().expect("sum").backward().expect("backward");
    let grads = ts.iter().map(|t| t.grad().map(|g| g.to_vec().expect("grad")).unwrap_or_default()).collect();
    (y.to_vec().expect("y"), grads)
}

/// Compare `f` on the CPU and wgpu backends, forward and backward.
pub fn check(name: &str, inputs: &[(Vec<f32>, Vec<usize>)], f: &Op<'_>, atol: f32, rtol: f32) {
    let Some(gpu) = gpu() else { return };
    check_on(&gpu, name, inputs, f, atol, rtol);
}

fn check_on(gpu: &Device, name: &str, inputs: &[(Vec<f32>, Vec<usize>)], f: &Op<'_>, atol: f32, rtol: f32) {
    let (yc, gc) = run(&cpu(), inputs, f);
    let (yg, gg) = run(gpu, inputs, f);
    assert_close(&format!("{name} forward"), &yg, &yc, atol, rtol);
    for (i, (a, b)) in gg.iter().zip(&gc).enumerate() {
        assert_close(&format!("{name} grad of input {i}"), a, b, atol, rtol);
    }
}

fn inp(shape: &[usize], seed: u64) -> (Vec<f32>, Vec<usize>) {
    (randv(shape.iter().product(), seed), shape.to_vec())
}

fn positive(shape: &[usize], seed: u64) -> (Vec<f32>, Vec<usize>) {
    let (v, s) = inp(shape, seed);
    (v.into_iter().map(|x| x.abs() + 0.2).collect(), s)
}

// (m, n, k); (33, 36, 20)…(130, 68, 36) are 4-aligned in k and n (the vec4 lavapipe
// path); the last two reach the tiled design's 128x128 tile, one with ragged edges.
const SIZES: [(usize, usize, usize); 12] = [
    (1, 1, 1),
    (7, 33, 257),
    (33, 7, 1),
    (257, 33, 7),
    (64, 64, 64),
    (65, 130, 17),
    (1, 257, 33),
    (33, 36, 20),
    (7, 4, 8),
    (130, 68, 36),
    (128, 128, 16),
    (257, 130, 19),
];

#[test]
fn matmul_all_layouts() {
    // Every WGSL design, whichever the adapter would pick by default.
    let devs = every_design();
    for gpu in &devs {
        for &(m, n, k) in &SIZES {
            for (ta, tb) in [(false, false), (true, false), (false, true), (true, true)] {
                for batch in [1, 3] {
                    let sa = if ta { [batch, k, m] } else { [batch, m, k] };
                    let sb = if tb { [batch, n, k] } else { [batch, k, n] };
                    let name = format!("bmm b{batch} m{m} n{n} k{k} ta{ta} tb{tb}");
                    check_on(
                        gpu,
                        &name,
                        &[inp(&sa, 1), inp(&sb, 2)],
                        &|t| t[0].bmm(&t[1], ta, tb),
                        1e-4,
                        1e-4,
                    );
                }
            }
        }
    }
}

#[test]
fn linear_fused_bias_activation_and_bias_grad() {
    // Bias and activation in the matmul's epilogue, the bias gradient beside the weight
    // gradient (an extra workgroup column), on every design; forward-only (no tape: the
    // activation replaces the product in place) as well as with gradients.
    for gpu in &every_design() {
        for (lead, i, o) in [(vec![7], 33, 257), (vec![2, 3], 5, 7), (vec![1], 1, 1), (vec![257], 64, 33)] {
            let mut xs = lead.clone();
            xs.push(i);
            let ins = [inp(&xs, 3), inp(&[o, i], 4), inp(&[o], 5)];
            let name = format!("linear {xs:?}->{o}");
            check_on(gpu, &name, &ins, &|t| t[0].linear(&t[1], Some(&t[2])), 1e-4, 1e-4);
            check_on(gpu, &format!("{name} no bias"), &ins[..2], &|t| t[0].linear(&t[1], None), 1e-4, 1e-4);
            check_on(
                gpu,
                &format!("{name} gelu"),
                &ins,
                &|t| t[0].linear_gelu(&t[1], Some(&t[2])),
                1e-4,
                1e-4,
            );
            check_on(
                gpu,
                &format!("{name} relu"),
                &ins,
                &|t| t[0].linear_relu(&t[1], Some(&t[2])),
                1e-4,
                1e-4,
            );
            let forward = |dev: &Device| {
                let t: Vec<Tensor> = ins.iter().map(|(d, s)| tensor(d, s, dev)).collect();
                zlik::autograd::no_grad(|| t[0].linear_gelu(&t[1], Some(&t[2])).and_then(|y| y.to_vec()))
                    .expect("forward")
            };
            assert_close(&format!("{name} gelu, no tape"), &forward(gpu), &forward(&cpu()), 1e-4, 1e-4);
        }
        // An input feeding two layers and a residual: its gradient accumulated in the
        // second layer's dx matmul.
        let ins = [inp(&[65, 36], 6), inp(&[36, 36], 7), inp(&[36, 36], 8), inp(&[36], 9)];
        let shared = |t: &[Tensor]| {
            let a = t[0].linear(&t[1], Some(&t[3]))?;
            t[0].linear_gelu(&t[2], None)?.add(&a)?.add(&t[0])
        };
        check_on(gpu, "linear, shared input", &ins, &shared, 1e-4, 1e-4);
        // The fused two-layer MLP (GELU's backward inside the hidden-gradient matmul).
        let ins = [inp(&[65, 36], 6), inp(&[20, 36], 7), inp(&[20], 8), inp(&[36, 20], 9), inp(&[36], 10)];
        let mlp = |t: &[Tensor]| {
            t[0].mlp(&t[1], Some(&t[2]), &t[3], Some(&t[4]), zlik::backend::UnaryOp::Gelu)?.add(&t[0])
        };
        check_on(gpu, "mlp + residual", &ins, &mlp, 1e-4, 1e-4);
    }
}

#[test]
fn binary_broadcasting() {
    let cases: [(&str, Vec<usize>, Vec<usize>); 5] = [
        ("row", vec![7, 33], vec![33]),
        ("same", vec![257], vec![257]),
        ("outer", vec![3, 1, 7], vec![1, 5, 1]),
        ("scalar", vec![1], vec![7, 33]),
        ("col", vec![33, 257], vec![33, 1]),
    ];
    for (name, a, b) in cases {
        check(&format!("add {name}"), &[inp(&a, 6), inp(&b, 7)], &|t| t[0].add(&t[1]), 1e-5, 1e-5);
        check(&format!("sub {name}"), &[inp(&a, 6), inp(&b, 7)], &|t| t[0].sub(&t[1]), 1e-5, 1e-5);
        check(&format!("mul {name}"), &[inp(&a, 6), inp(&b, 7)], &|t| t[0].mul(&t[1]), 1e-5, 1e-5);
        check(&format!("div {name}"), &[inp(&a, 6), positive(&b, 7)], &|t| t[0].div(&t[1]), 1e-4, 1e-4);
    }
}

#[test]
fn unary_maps() {
    for shape in [vec![1], vec![7], vec![33, 257]] {
        let x = inp(&shape, 8);
        check("relu", std::slice::from_ref(&x), &|t| t[0].relu(), 1e-6, 1e-5);
        check("gelu", std::slice::from_ref(&x), &|t| t[0].gelu(), 1e-6, 1e-5);
        check("exp", std::slice::from_ref(&x), &|t| t[0].exp(), 1e-6, 1e-5);
        check("square", std::slice::from_ref(&x), &|t| t[0].square(), 1e-6, 1e-5);
        check("affine", std::slice::from_ref(&x), &|t| t[0].affine(-2.5, 0.5), 1e-6, 1e-5);
        check("sqrt", &[positive(&shape, 9)], &|t| t[0].sqrt(), 1e-6, 1e-5);
    }
}

#[test]
fn reductions() {
    for axis in 0..3 {
        check(&format!("sum axis {axis}"), &[inp(&[7, 33, 5], 10)], &|t| t[0].sum(axis), 1e-5, 1e-5);
    }
    check("sum rows 257", &[inp(&[33, 257], 11)], &|t| t[0].sum(1), 1e-4, 1e-5);
    check("mean", &[inp(&[257, 33], 11)], &|t| t[0].mean(0), 1e-5, 1e-5);
    check("sum_all 1", &[inp(&[1], 12)], &|t| t[0].sum_all(), 1e-5, 1e-5);
    check("sum_all big", &[inp(&[257, 33, 7], 13)], &|t| t[0].sum_all(), 1e-3, 1e-4);
    check("expand", &[inp(&[7, 1, 3], 14)], &|t| t[0].expand(&[2, 7, 33, 3]), 1e-5, 1e-5);
}

/// Every kernel design this adapter can run: tiled matmul + workgroup-per-row kernels
/// (GPUs), lanes or subgroup matmul + lane-per-row kernels (software Vulkan).
fn every_design() -> Vec<Device> {
    use zlik::gpu::MatmulKernel;
    [MatmulKernel::Tiled, MatmulKernel::Lanes, MatmulKernel::Subgroup]
        .into_iter()
        .filter_map(gpu_with)
        .collect()
}

#[test]
fn softmax_rows() {
    for gpu in &every_design() {
        for shape in [vec![7, 33], vec![1, 1], vec![3, 257], vec![5, 1000]] {
            check_on(gpu, &format!("softmax {shape:?}"), &[inp(&shape, 15)], &|t| t[0].softmax(), 1e-6, 1e-4);
        }
    }
}

#[test]
fn layernorm_rows() {
    for gpu in &every_design() {
        // 600x300: three row chunks and two column blocks of the GPU parameter reduction.
        for (r, c) in [(7, 33), (257, 256), (1, 7), (33, 1000), (600, 300)] {
            check_on(
                gpu,
                &format!("layernorm {r}x{c}"),
                &[inp(&[r, c], 16), inp(&[c], 17), inp(&[c], 18)],
                &|t| t[0].layernorm(&t[1], &t[2], 1e-5),
                1e-4,
                1e-4,
            );
        }
    }
}

#[test]
fn residual_layernorm_rows() {
    // The fused post-LN sub-layer, with and without dropout: same values, same masks
    // (forward and the branch gradient) as the CPU backend.
    for gpu in &every_design() {
        for (r, c) in [(7, 33), (257, 64), (1, 7)] {
            for p in [0.0, 0.3] {
                check_on(
                    gpu,
                    &format!("residual layernorm {r}x{c} dropout {p}"),
                    &[inp(&[r, c], 16), inp(&[r, c], 19), inp(&[c], 17), inp(&[c], 18)],
                    &|t| t[0].residual_layernorm(&t[1], &t[2], &t[3], 1e-5, p, 77),
                    1e-4,
                    1e-4,
                );
            }
        }
    }
}

#[test]
fn batchnorm_train_and_eval() {
    for (n, c) in [(7, 33), (257, 5), (2, 1), (64, 128)] {
        for training in [true, false] {
            let dev_stats = |t: &[Tensor]| -> Result<Tensor> {
                let dev = t[0].device();
                let rm = Tensor::from_vec(randv(c, 20).iter().map(|x| x * 0.1).collect(), &[c], dev)?;
                let rv = Tensor::from_vec(vec![0.8; c], &[c], dev)?;
                let y = t[0].batchnorm1d(
                    &BatchNormTensors { gamma: &t[1], beta: &t[2], running_mean: &rm, running_var: &rv },
                    training,
                    1e-5,
                    0.1,
                )?;
                // Fold the updated running statistics into the output so they are compared too.
                y.add(&rm.mul(&rv)?.expand(&[n, c])?.detach())
            };
            check(
                &format!("batchnorm {n}x{c} training={training}"),
                &[inp(&[n, c], 19), inp(&[c], 21), inp(&[c], 22)],
                &dev_stats,
                1e-4,
                1e-4,
            );
        }
    }
}

#[test]
fn dropout_masks_match() {
    for shape in [vec![1], vec![257, 33]] {
        check("dropout", &[inp(&shape, 23)], &|t| t[0].dropout(0.3, 1234, true), 1e-6, 1e-5);
    }
}

#[test]
fn attention_fused() {
    // Every adapter profile (the attention kernels are the same; their neighbours differ).
    let devs = every_design();
    // (B, Lq, Lk, H, dh)
    for (b, lq, lk, h, dh) in [
        (1, 1, 1, 1, 1),
        (2, 7, 7, 2, 4),
        (3, 10, 10, 4, 16),
        (2, 33, 33, 1, 8),
        (1, 7, 33, 2, 8),
        (2, 5, 3, 2, 64),
        // 64 (batch, head) pairs per dK/dV workgroup, each key summing over 40 queries.
        (40, 40, 1, 2, 4),
    ] {
        for causal in [false, true] {
            for p in [0.0, 0.2] {
                let name = format!("attention B{b} Lq{lq} Lk{lk} H{h} dh{dh} causal={causal} p={p}");
                devs.iter().for_each(|gpu| {
                    check_on(
                        gpu,
                        &name,
                        &[inp(&[b, lq, h * dh], 24), inp(&[b, lk, h * dh], 25), inp(&[b, lk, h * dh], 26)],
                        &|t| Tensor::attention(&t[0], &t[1], &t[2], h, causal, p, 77),
                        1e-5,
                        1e-4,
                    )
                });
                // One query set shared by 3 batch entries (TSA's router), no broadcast.
                devs.iter().for_each(|gpu| {
                    check_on(
                        gpu,
                        &format!("{name}, queries shared x3"),
                        &[
                            inp(&[b, lq, h * dh], 24),
                            inp(&[3 * b, lk, h * dh], 25),
                            inp(&[3 * b, lk, h * dh], 26),
                        ],
                        &|t| Tensor::attention(&t[0], &t[1], &t[2], h, causal, p, 77),
                        1e-5,
                        1e-4,
                    )
                });
            }
        }
    }
}

#[test]
fn attention_along_an_inner_axis() {
    // [B1, L, B2, NH·dh] operands attended along L (entry b1·B2 + b2), no permute: TSA's
    // dimension stage. Queries 4-D with K/V 3-D, the reverse with shared queries, and
    // all 4-D.
    let devs = every_design();
    let (b1, l, b2, c, h, dh) = (2, 7, 3, 5, 2, 4);
    let w = h * dh;
    let cases: [(&str, Vec<usize>, Vec<usize>); 3] = [
        ("q 4-D, kv 3-D", vec![b1, l, b2, w], vec![b1 * b2, c, w]),
        ("q shared, kv 4-D", vec![b2, c, w], vec![b1, l, b2, w]),
        ("all 4-D", vec![b1, l, b2, w], vec![b1, c, b2, w]),
    ];
    for (name, qs, ks) in cases {
        for p in [0.0, 0.2] {
            let ins = [inp(&qs, 41), inp(&ks, 42), inp(&ks, 43)];
            for gpu in &devs {
                let f = |t: &[Tensor]| Tensor::attention(&t[0], &t[1], &t[2], h, false, p, 78);
                check_on(gpu, &format!("attention {name} p={p}"), &ins, &f, 1e-5, 1e-4);
            }
        }
    }
}

/// K/V sets read in place (a planning call's one memory for K samples) mean exactly the
/// broadcast they replace: entry b attends set b / (B/G). On the CPU and every GPU design,
/// against `Tensor::attention` on the materialised copies; refused while recording.
#[test]
fn attention_kv_sets_equal_their_broadcast() {
    let mut devs = vec![cpu()];
    devs.extend(every_design());
    // (B, G, Lq, Lk, H, dh): quick's cross-attention (3 queries, 10 memory segments), a
    // ragged one, and a set per entry.
    for (b, g, lq, lk, h, dh) in [(24, 8, 3, 10, 2, 32), (15, 5, 7, 3, 1, 4), (4, 4, 2, 5, 2, 8)] {
        let w = h * dh;
        let (q, k, v) = (inp(&[b, lq, w], 51), inp(&[g, lk, w], 52), inp(&[g, lk, w], 53));
        for dev in &devs {
            let t = |(d, s): &(Vec<f32>, Vec<usize>)| tensor(d, s, dev);
            let (qt, kt, vt) = (t(&q), t(&k), t(&v));
            let sets = zlik::autograd::no_grad(|| Tensor::attention_kv_sets(&qt, &kt, &vt, h)).unwrap();
            let copies = |x: &Tensor| {
                x.reshape(&[g, 1, lk, w])
                    .unwrap()
                    .expand(&[g, b / g, lk, w])
                    .unwrap()
                    .reshape(&[b, lk, w])
                    .unwrap()
            };
            let want = Tensor::attention(&qt, &copies(&kt), &copies(&vt), h, false, 0.0, 0).unwrap();
            let name = format!("attention_kv_sets B{b} G{g} Lq{lq} Lk{lk} on {dev:?}");
            assert_close(&name, &sets.to_vec().unwrap(), &want.to_vec().unwrap(), 0.0, 0.0);
        }
    }
    let dev = cpu();
    let k = tensor(&randv(4 * 8, 1), &[1, 4, 8], &dev);
    k.set_requires_grad(true);
    let q = tensor(&randv(3 * 2 * 8, 2), &[3, 2, 8], &dev);
    let e = Tensor::attention_kv_sets(&q, &k, &k, 2).unwrap_err().to_string();
    assert!(e.contains("no backward"), "{e}");
}

#[test]
fn data_movement() {
    check("permute", &[inp(&[2, 3, 4, 5], 27)], &|t| t[0].permute(&[0, 2, 1, 3]), 0.0, 0.0);
    check("permute2", &[inp(&[7, 33, 2], 28)], &|t| t[0].permute(&[2, 0, 1]), 0.0, 0.0);
    check("narrow", &[inp(&[7, 33, 3], 29)], &|t| t[0].narrow(1, 5, 20), 0.0, 0.0);
    check("repeat", &[inp(&[3, 7, 2], 30)], &|t| t[0].repeat(1, 3), 1e-6, 0.0);
    check("pad_repeat_last", &[inp(&[2, 8, 5, 4], 31)], &|t| t[0].pad_repeat_last(2, 1), 1e-6, 0.0);
    check(
        "concat",
        &[inp(&[2, 3, 4], 32), inp(&[2, 5, 4], 33)],
        &|t| Tensor::concat(&[&t[0], &t[1]], 1),
        0.0,
        0.0,
    );
    check("reshape", &[inp(&[6, 4], 34)], &|t| t[0].reshape(&[2, 12])?.scale(2.0), 0.0, 0.0);
}

#[test]
fn losses() {
    check("mse", &[inp(&[33, 6], 35), inp(&[33, 6], 36)], &|t| t[0].mse(&t[1]), 1e-6, 1e-4);
    check(
        "vicreg",
        &[inp(&[64, 16], 37), inp(&[64, 16], 38)],
        &|t| Ok(zlik::nn::vicreg(&t[0], &t[1], Default::default())?.total),
        1e-4,
        1e-4,
    );
}

/// Under `ZLIK_VULKAN_VALIDATION=1` (the test command's second pass) the layer really
/// runs and its messages reach the check: compiling a kernel makes the layer send its
/// one known, allowed message. Without wgpu's DEBUG instance flag (release builds) the
/// layer loads but its messages are dropped, and every validated test passes unchecked.
#[test]
fn the_validation_layer_is_active_when_asked() {
    let Some(gpu) = gpu() else { return };
    if !zlik::gpu::validation::enabled() {
        return;
    }
    let x = tensor(&[1.0, -2.0, 3.0], &[3], &gpu);
    let y = x.scale(7.0).and_then(|y| y.to_vec()).expect("a kernel runs");
    assert_eq!(y, vec![7.0, -14.0, 21.0]);
    assert!(zlik::gpu::validation::allowed_seen() > 0, "no message from the validation layer");
}

//! Every backward pass on the CPU backend against central finite differences
//! (micrograd-style, tiny shapes): d/dx_j Σ w∘f(x) ≈ (L(x + εe_j) − L(x − εe_j)) / 2ε.
use crate::common::*;
use zlik::autograd::BatchNormTensors;
use zlik::{no_grad, Result, Tensor};

type Op<'a> = dyn Fn(&[Tensor]) -> Result<Tensor> + 'a;

const EPS: f32 = 1e-2;

fn gradcheck(name: &str, inputs: &[(Vec<f32>, Vec<usize>)], f: &Op<'_>, tol: f32) {
    let dev = cpu();
    let make = |vals: &[Vec<f32>], grad: bool| -> Vec<Tensor> {
        vals.iter()
            .zip(inputs)
            .map(|(v, (_, s))| {
                let t = tensor(v, s, &dev);
                t.set_requires_grad(grad);
                t
            })
            .collect()
    };
    let base: Vec<Vec<f32>> = inputs.iter().map(|(v, _)| v.clone()).collect();
    let ts = make(&base, true);
    let y = f(&ts).expect("forward");
    let w = randv(y.numel(), 4242);
    let loss_of = |y: &Tensor| -> f64 {
        let v = y.to_vec().expect("y");
        v.iter().zip(&w).map(|(a, b)| (*a as f64) * (*b as f64)).sum()
    };
    let wt = tensor(&w, y.shape(), &dev);
    y.mul(&wt).unwrap().sum_all().unwrap().backward().expect("backward");
    for (i, t) in ts.iter().enumerate() {
        let analytic = t.grad().map(|g| g.to_vec().unwrap()).unwrap_or_else(|| vec![0.0; t.numel()]);
        let mut numeric = vec![0.0f32; t.numel()];
        for j in 0..t.numel() {
            let at = |delta: f32| {
                let mut vals = base.clone();
                vals[i][j] += delta;
                no_grad(|| loss_of(&f(&make(&vals, false)).expect("forward")))
            };
            numeric[j] = ((at(EPS) - at(-EPS)) / (2.0 * EPS as f64)) as f32;
        }
        assert_close(&format!("{name}: d/d input {i}"), &analytic, &numeric, tol, tol);
    }
}

fn inp(shape: &[usize], seed: u64) -> (Vec<f32>, Vec<usize>) {
    (randv(shape.iter().product(), seed), shape.to_vec())
}

/// Values bounded away from 0 (for relu's kink, sqrt and division).
fn away(shape: &[usize], seed: u64) -> (Vec<f32>, Vec<usize>) {
    let (v, s) = inp(shape, seed);
    (v.into_iter().map(|x| x.signum() * (x.abs() + 0.3)).collect(), s)
}

#[test]
fn pointwise_and_broadcast() {
    gradcheck("add", &[inp(&[3, 4], 1), inp(&[4], 2)], &|t| t[0].add(&t[1]), 1e-2);
    gradcheck("sub", &[inp(&[3, 1], 1), inp(&[1, 4], 2)], &|t| t[0].sub(&t[1]), 1e-2);
    gradcheck("mul", &[inp(&[2, 3, 4], 3), inp(&[3, 1], 4)], &|t| t[0].mul(&t[1]), 1e-2);
    gradcheck("div", &[inp(&[3, 4], 5), away(&[4], 6)], &|t| t[0].div(&t[1]), 2e-2);
    gradcheck("relu", &[away(&[5, 3], 7)], &|t| t[0].relu(), 1e-2);
    gradcheck("gelu", &[inp(&[5, 3], 8)], &|t| t[0].gelu(), 1e-2);
    gradcheck(
        "sqrt",
        &[(away(&[6], 9).0.iter().map(|x| x.abs()).collect(), vec![6])],
        &|t| t[0].sqrt(),
        2e-2,
    );
    gradcheck("exp", &[inp(&[6], 10)], &|t| t[0].exp(), 1e-2);
    gradcheck("square", &[inp(&[6], 11)], &|t| t[0].square(), 1e-2);
    gradcheck("affine", &[inp(&[6], 12)], &|t| t[0].affine(3.0, -1.0), 1e-2);
}

#[test]
fn reductions_and_matmul() {
    gradcheck("sum", &[inp(&[3, 4, 2], 13)], &|t| t[0].sum(1), 1e-2);
    gradcheck("mean", &[inp(&[3, 4], 14)], &|t| t[0].mean(0), 1e-2);
    gradcheck("expand", &[inp(&[3, 1], 15)], &|t| t[0].expand(&[2, 3, 4]), 1e-2);
    gradcheck(
        "linear",
        &[inp(&[2, 3, 4], 16), inp(&[5, 4], 17), inp(&[5], 18)],
        &|t| t[0].linear(&t[1], Some(&t[2])),
        1e-2,
    );
    // x feeding two layers and a residual, one weight used twice: the gradients the
    // linear backward accumulates in place (x's in its dx matmul) are complete.
    gradcheck(
        "linear, shared input and weight",
        &[inp(&[3, 4], 21), inp(&[4, 4], 22), inp(&[4, 4], 23), inp(&[4], 24)],
        &|t| {
            let a = t[0].linear(&t[1], Some(&t[3]))?.gelu()?;
            let b = t[0].linear_gelu(&t[2], None)?;
            a.add(&b)?.add(&t[0])?.linear(&t[1], Some(&t[3]))
        },
        2e-2,
    );
    gradcheck(
        "mlp (fused), input also residual",
        &[inp(&[3, 4], 25), inp(&[5, 4], 26), inp(&[5], 27), inp(&[4, 5], 28), inp(&[4], 29)],
        &|t| t[0].mlp(&t[1], Some(&t[2]), &t[3], Some(&t[4]), zlik::backend::UnaryOp::Gelu)?.add(&t[0]),
        2e-2,
    );
    for (ta, tb) in [(false, false), (true, false), (false, true), (true, true)] {
        let sa = if ta { [2, 4, 3] } else { [2, 3, 4] };
        let sb = if tb { [2, 5, 4] } else { [2, 4, 5] };
        gradcheck(
            &format!("bmm ta={ta} tb={tb}"),
            &[inp(&sa, 19), inp(&sb, 20)],
            &|t| t[0].bmm(&t[1], ta, tb),
            1e-2,
        );
    }
}

#[test]
fn normalisation_and_softmax() {
    gradcheck("softmax", &[inp(&[3, 5], 21)], &|t| t[0].softmax(), 1e-2);
    gradcheck(
        "layernorm",
        &[inp(&[3, 6], 22), inp(&[6], 23), inp(&[6], 24)],
        &|t| t[0].layernorm(&t[1], &t[2], 1e-5),
        2e-2,
    );
    for training in [true, false] {
        gradcheck(
            &format!("batchnorm training={training}"),
            &[inp(&[5, 3], 25), inp(&[3], 26), inp(&[3], 27)],
            &|t| {
                let dev = t[0].device();
                let (rm, rv) = (Tensor::full(&[3], 0.1, dev)?, Tensor::full(&[3], 0.7, dev)?);
                t[0].batchnorm1d(
                    &BatchNormTensors { gamma: &t[1], beta: &t[2], running_mean: &rm, running_var: &rv },
                    training,
                    1e-5,
                    0.1,
                )
            },
            2e-2,
        );
    }
    gradcheck("dropout", &[inp(&[4, 5], 28)], &|t| t[0].dropout(0.4, 9, true), 1e-2);
}

#[test]
fn attention_backward() {
    for causal in [false, true] {
        for p in [0.0, 0.25] {
            gradcheck(
                &format!("attention causal={causal} p={p}"),
                &[inp(&[2, 3, 4], 29), inp(&[2, 4, 4], 30), inp(&[2, 4, 4], 31)],
                &|t| Tensor::attention(&t[0], &t[1], &t[2], 2, causal, p, 5),
                2e-2,
            );
            gradcheck(
                &format!("attention, 2 query sets for 6 entries, causal={causal} p={p}"),
                &[inp(&[2, 3, 4], 29), inp(&[6, 4, 4], 30), inp(&[6, 4, 4], 31)],
                &|t| Tensor::attention(&t[0], &t[1], &t[2], 2, causal, p, 5),
                2e-2,
            );
        }
    }
}

/// Attention along an inner axis means exactly the permute it replaces: `[B1, L, B2, w]`
/// attended along L is `[B1·B2, L, w]` after moving B2 before L, entry b1·B2 + b2.
#[test]
fn inner_axis_attention_equals_the_permuted_one() {
    let dev = cpu();
    let make = |seed, shape: &[usize]| {
        let t = tensor(&randv(shape.iter().product(), seed), shape, &dev);
        t.set_requires_grad(true);
        t
    };
    let (q, k, v) = (make(5, &[2, 6, 3, 8]), make(6, &[2, 4, 3, 8]), make(7, &[2, 4, 3, 8]));
    let w = tensor(&randv(2 * 6 * 3 * 8, 8), &[2, 6, 3, 8], &dev);
    let inner = Tensor::attention(&q, &k, &v, 2, false, 0.3, 9).unwrap();
    inner.mul(&w).unwrap().sum_all().unwrap().backward().unwrap();
    let grads = |t: &Tensor| t.grad().unwrap().to_vec().unwrap();
    let (gq, gv) = (grads(&q), grads(&v));
    q.zero_grad();
    v.zero_grad();
    let flat = |t: &Tensor, l| t.permute(&[0, 2, 1, 3]).unwrap().reshape(&[6, l, 8]).unwrap();
    let permuted = Tensor::attention(&flat(&q, 6), &flat(&k, 4), &flat(&v, 4), 2, false, 0.3, 9).unwrap();
    let back = permuted.reshape(&[2, 3, 6, 8]).unwrap().permute(&[0, 2, 1, 3]).unwrap();
    back.mul(&w).unwrap().sum_all().unwrap().backward().unwrap();
    assert_close(
        "inner-axis vs permuted output",
        &inner.to_vec().unwrap(),
        &back.to_vec().unwrap(),
        1e-6,
        1e-6,
    );
    assert_close("inner-axis vs permuted dq", &gq, &grads(&q), 1e-6, 1e-6);
    assert_close("inner-axis vs permuted dv", &gv, &grads(&v), 1e-6, 1e-6);
}

/// Shared query sets mean exactly the broadcast they replace: entry b uses set b % Bq.
#[test]
fn shared_queries_equal_their_broadcast() {
    let dev = cpu();
    let make = |seed, shape: &[usize]| {
        let t = tensor(&randv(shape.iter().product(), seed), shape, &dev);
        t.set_requires_grad(true);
        t
    };
    let (q, k, v) = (make(1, &[3, 5, 8]), make(2, &[12, 4, 8]), make(3, &[12, 4, 8]));
    let w = tensor(&randv(12 * 5 * 8, 4), &[12, 5, 8], &dev);
    let run = |q_in: &Tensor| {
        let y = Tensor::attention(q_in, &k, &v, 2, false, 0.3, 9).unwrap();
        y.mul(&w).unwrap().sum_all().unwrap().backward().unwrap();
        y.to_vec().unwrap()
    };
    let shared = run(&q);
    let (gq, gk) = (q.grad().unwrap().to_vec().unwrap(), k.grad().unwrap().to_vec().unwrap());
    q.zero_grad();
    k.zero_grad();
    let broadcast =
        q.reshape(&[1, 3, 5, 8]).unwrap().expand(&[4, 3, 5, 8]).unwrap().reshape(&[12, 5, 8]).unwrap();
    let explicit = run(&broadcast);
    assert_close("shared vs broadcast output", &shared, &explicit, 1e-6, 1e-6);
    assert_close("shared vs broadcast dq", &gq, &q.grad().unwrap().to_vec().unwrap(), 1e-5, 1e-5);
    assert_close("shared vs broadcast dk", &gk, &k.grad().unwrap().to_vec().unwrap(), 1e-6, 1e-6);
}

#[test]
fn data_movement() {
    gradcheck("permute", &[inp(&[2, 3, 4], 32)], &|t| t[0].permute(&[2, 0, 1]), 1e-2);
    gradcheck("narrow", &[inp(&[2, 5], 33)], &|t| t[0].narrow(1, 1, 3), 1e-2);
    gradcheck("concat", &[inp(&[2, 2], 34), inp(&[2, 3], 35)], &|t| Tensor::concat(&[&t[0], &t[1]], 1), 1e-2);
    gradcheck("repeat", &[inp(&[2, 3], 36)], &|t| t[0].repeat(0, 3), 1e-2);
    gradcheck("pad_repeat_last", &[inp(&[2, 3, 2], 37)], &|t| t[0].pad_repeat_last(1, 1), 1e-2);
}

#[test]
fn losses() {
    gradcheck("mse", &[inp(&[4, 3], 38), inp(&[4, 3], 39)], &|t| t[0].mse(&t[1]), 1e-2);
    gradcheck("vicreg variance", &[inp(&[6, 3], 40)], &|t| zlik::nn::loss_terms::variance(&t[0]), 2e-2);
    gradcheck("vicreg covariance", &[inp(&[6, 3], 41)], &|t| zlik::nn::loss_terms::covariance(&t[0]), 2e-2);
    gradcheck(
        "vicreg total",
        &[inp(&[6, 3], 42), inp(&[6, 3], 43)],
        &|t| Ok(zlik::nn::vicreg(&t[0], &t[1], Default::default())?.total),
        3e-2,
    );
}

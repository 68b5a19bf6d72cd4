use std::time::Instant;
use zlik::backend::{Backend, MatmulSpec};
use zlik::gpu::{AdapterChoice, GpuBackend, MatmulKernel};
fn main() {
    let shapes: Vec<(usize, usize, usize, bool, bool)> = vec![
        (6400, 64, 64, false, true),
        (6400, 128, 64, false, true),
        (6400, 64, 128, false, false),
        (64, 64, 6400, true, false),
        (128, 64, 6400, true, false),
        (512, 512, 512, false, false),
    ];
    let kinds = [MatmulKernel::Lanes, MatmulKernel::Subgroup];
    let devs: Vec<GpuBackend> = kinds
        .iter()
        .map(|&k| GpuBackend::new(AdapterChoice::Software).unwrap().with_matmul(k).unwrap())
        .collect();
    for &(m, n, k, ta, tb) in &shapes {
        let mut line = format!("{m}x{n}x{k} ta{} tb{}:", ta as u8, tb as u8);
        for round in 0..2 {
            for (g, kind) in devs.iter().zip(kinds) {
                let a = g.upload(&vec![0.5f32; m * k]).unwrap();
                let b = g.upload(&vec![0.25f32; k * n]).unwrap();
                let s = MatmulSpec {
                    batch: 1,
                    m,
                    n,
                    k,
                    trans_a: ta,
                    trans_b: tb,
                    a_batch_stride: 0,
                    b_batch_stride: 0,
                };
                let _ = g.matmul(&a, &b, None, &s).unwrap();
                g.sync().unwrap();
                let reps = 20;
                let t0 = Instant::now();
                for _ in 0..reps {
                    let _c = g.matmul(&a, &b, None, &s).unwrap();
                }
                g.sync().unwrap();
                let t = t0.elapsed().as_secs_f64() / reps as f64;
                if round == 1 {
                    line += &format!(
                        " {kind:?} {:.2} ms ({:.1} GF/s)",
                        t * 1e3,
                        2.0 * (m * n * k) as f64 / t / 1e9
                    );
                }
            }
        }
        println!("{line}");
    }
}

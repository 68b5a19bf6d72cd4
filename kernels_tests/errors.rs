//! Bad input gets a message naming the op and the shapes, never a panic.
use crate::common::*;
use zlik::Tensor;

#[test]
fn shape_mismatch_names_op_and_shapes() {
    let dev = cpu();
    let a = tensor(&randv(6, 1), &[2, 3], &dev);
    let b = tensor(&randv(8, 2), &[2, 4], &dev);
    let e = a.add(&b).unwrap_err().to_string();
    assert!(e.contains("add") && e.contains("[2, 3]") && e.contains("[2, 4]"), "{e}");
    let e = a.bmm(&b, false, false).unwrap_err().to_string();
    assert!(e.contains("bmm") && e.contains("inner dims"), "{e}");
    let e = Tensor::from_vec(vec![1.0; 5], &[2, 3], &dev).unwrap_err().to_string();
    assert!(e.contains("5 values") && e.contains("[2, 3]"), "{e}");
}

#[test]
fn backward_needs_a_scalar() {
    let dev = cpu();
    let a = tensor(&randv(6, 1), &[2, 3], &dev);
    a.set_requires_grad(true);
    let e = a.relu().unwrap().backward().unwrap_err().to_string();
    assert!(e.contains("scalar") && e.contains("relu"), "{e}");
}

#[test]
fn frozen_parameters_get_no_gradient_and_no_grad_records_nothing() {
    let dev = cpu();
    let a = tensor(&randv(6, 1), &[2, 3], &dev);
    let b = tensor(&randv(6, 2), &[2, 3], &dev);
    a.set_requires_grad(true);
    b.set_requires_grad(false);
    a.mul(&b).unwrap().sum_all().unwrap().backward().unwrap();
    assert!(a.grad().is_some() && b.grad().is_none());
    // Accumulation: a second backward adds.
    let g1 = a.grad().unwrap().to_vec().unwrap();
    a.mul(&b).unwrap().sum_all().unwrap().backward().unwrap();
    let g2 = a.grad().unwrap().to_vec().unwrap();
    assert_close("accumulated grad", &g2, &g1.iter().map(|x| 2.0 * x).collect::<Vec<_>>(), 1e-6, 1e-6);
    let y = zlik::no_grad(|| a.mul(&b).unwrap());
    assert!(!y.requires_grad());
}

#[test]
fn mixing_devices_is_an_error() {
    let Some(gpu) = gpu() else { return };
    let a = tensor(&randv(6, 1), &[2, 3], &cpu());
    let b = tensor(&randv(6, 2), &[2, 3], &gpu);
    let e = a.add(&b).unwrap_err().to_string();
    assert!(e.contains("different devices"), "{e}");
}

#[test]
fn nan_check_names_the_first_bad_op() {
    let check = |dev: &zlik::Device| {
        let a = tensor(&[1.0, -4.0, 9.0], &[3], dev);
        let e = zlik::autograd::with_nan_check(|| a.sqrt().and_then(|r| r.scale(2.0))).unwrap_err();
        let msg = e.to_string();
        assert!(msg.contains("`sqrt`") && msg.contains("element 1"), "{msg}");
        // Off by default: the NaN flows on silently.
        assert!(a.sqrt().unwrap().to_vec().unwrap()[1].is_nan());
    };
    check(&cpu());
    if let Some(g) = gpu() {
        check(&g);
    }
}

#[test]
fn oversized_tensor_is_an_error_not_a_panic() {
    let Some(_) = gpu() else { return };
    // A private device: an allocation failure must not leak into other tests' devices.
    let g = zlik::gpu::GpuBackend::new(zlik::gpu::AdapterChoice::Gpu)
        .or_else(|_| zlik::gpu::GpuBackend::new(zlik::gpu::AdapterChoice::Software))
        .unwrap();
    let limit = g.report.max_storage_buffer_bytes;
    let dev = zlik::Device(std::sync::Arc::new(g));
    let n = (limit / 4 + 1) as usize;
    let e = Tensor::zeros(&[n], &dev).unwrap_err().to_string();
    assert!(e.contains("storage-buffer limit") && e.contains("allocating"), "{e}");
    // The device is still usable afterwards.
    let t = tensor(&[1.0, 2.0], &[2], &dev);
    assert_eq!(t.scale(3.0).unwrap().to_vec().unwrap(), vec![3.0, 6.0]);
}

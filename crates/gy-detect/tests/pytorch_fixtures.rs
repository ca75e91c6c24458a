//! The raw head outputs equal PyTorch's on the fixture weights and input
//! (../shared/fixtures/detector): max |diff| <= 1e-3 x max |value| per map.

use gy_detect::nn::{Network, Tensor, Weights};
use gy_detect::{Architecture, ModelConfig};

fn check(model: &str, weights: &str, io: &str) {
    let Some(dir) = gy_testdata::shared!("fixtures/detector") else {
        return;
    };
    let arch = Architecture::from_config(&ModelConfig::load(model).unwrap(), Some(3)).unwrap();
    let net = Network::new(arch, &Weights::load(&dir.join(weights)).unwrap()).unwrap();
    let io = Weights::load(&dir.join(io)).unwrap();
    let (shape, images) = &io.tensors["images"];
    let input = Tensor::from_vec(shape[1], shape[2], shape[3], images.clone());
    let maps = net.forward(&input);
    assert_eq!(maps.len(), 3);
    for (map, name) in maps.iter().zip(["p3", "p4", "p5"]) {
        let (s, reference) = &io.tensors[name];
        assert_eq!(&[1, map.na, map.h, map.w, map.no][..], &s[..], "{model} {name} shape");
        let max_ref = reference.iter().fold(0.0f32, |m, v| m.max(v.abs()));
        let max_err = map
            .data
            .iter()
            .zip(reference)
            .fold(0.0f32, |m, (a, b)| m.max((a - b).abs()));
        eprintln!(
            "{model} {name}: max |diff| {max_err:e}, max |ref| {max_ref}, ratio {:e}",
            max_err / max_ref
        );
        assert!(
            max_err <= 1e-3 * max_ref,
            "{model} {name}: max |diff| {max_err} > 1e-3 x {max_ref}"
        );
    }
}

#[test]
fn yolov5s_matches_pytorch() {
    check("yolov5s", "yolov5s_nc3.safetensors", "yolov5s_nc3_io.safetensors");
}

#[test]
fn gy_matches_pytorch() {
    check("gy", "gy_nc3.safetensors", "gy_nc3_io.safetensors");
}

#[test]
fn any_multiple_of_32_runs_with_finite_outputs() {
    let Some(dir) = gy_testdata::shared!("fixtures/detector") else {
        return;
    };
    let arch = Architecture::from_config(&ModelConfig::load("gy").unwrap(), Some(3)).unwrap();
    let net = Network::new(arch, &Weights::load(&dir.join("gy_nc3.safetensors")).unwrap()).unwrap();
    for (h, w) in [(64, 64), (96, 160), (480, 640)] {
        let input = Tensor::from_vec(
            3,
            h,
            w,
            (0..3 * h * w).map(|i| ((i * 37) % 251) as f32 / 250.0).collect(),
        );
        let maps = net.forward(&input);
        let sizes: Vec<(usize, usize)> = maps.iter().map(|m| (m.h, m.w)).collect();
        assert_eq!(sizes, vec![(h / 8, w / 8), (h / 16, w / 16), (h / 32, w / 32)]);
        assert!(maps.iter().all(|m| m.data.iter().all(|v| v.is_finite())), "{h}x{w}");
    }
}

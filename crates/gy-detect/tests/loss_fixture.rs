//! YOLOv5 v7.0's ComputeLoss and build_targets against ../shared/fixtures/train/loss_fixture
//! (see that folder's README for how it was made).

use gy_detect::loss::{build_targets, compute_loss, LevelOutput, LossConfig, Target};
use safetensors::{Dtype, SafeTensors};

fn f32s(st: &SafeTensors, name: &str) -> Vec<f32> {
    let t = st.tensor(name).unwrap();
    assert_eq!(t.dtype(), Dtype::F32, "{name}");
    t.data()
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes(b.try_into().unwrap()))
        .collect()
}

fn f64s(st: &SafeTensors, name: &str) -> Vec<f64> {
    let t = st.tensor(name).unwrap();
    assert_eq!(t.dtype(), Dtype::F64, "{name}");
    t.data()
        .chunks_exact(8)
        .map(|b| f64::from_le_bytes(b.try_into().unwrap()))
        .collect()
}

fn i64s(st: &SafeTensors, name: &str) -> Vec<i64> {
    let t = st.tensor(name).unwrap();
    assert_eq!(t.dtype(), Dtype::I64, "{name}");
    t.data()
        .chunks_exact(8)
        .map(|b| i64::from_le_bytes(b.try_into().unwrap()))
        .collect()
}

#[test]
fn targets_and_loss_match_compute_loss() {
    let Some(path) = gy_testdata::shared!("fixtures/train/loss_fixture.safetensors") else {
        return;
    };
    let bytes = std::fs::read(path).unwrap();
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let targets: Vec<Target> = f32s(&st, "targets")
        .chunks_exact(6)
        .map(|t| Target {
            image: t[0] as usize,
            class: t[1] as usize,
            cx: t[2] as f64,
            cy: t[3] as f64,
            w: t[4] as f64,
            h: t[5] as f64,
        })
        .collect();
    let anchors: Vec<Vec<[f64; 2]>> = f32s(&st, "anchors_grid")
        .chunks_exact(6)
        .map(|l| l.chunks_exact(2).map(|a| [a[0] as f64, a[1] as f64]).collect())
        .collect();
    let (w, h) = (320usize, 256usize);
    let strides = [8usize, 16, 32];
    let grids: Vec<(usize, usize)> = strides.iter().map(|s| (w / s, h / s)).collect();

    let assigned = build_targets(&targets, &anchors, &grids, 4.0);
    for (i, lt) in assigned.iter().enumerate() {
        let tcls = i64s(&st, &format!("tcls{i}"));
        let indices = i64s(&st, &format!("indices{i}"));
        let tbox = f32s(&st, &format!("tbox{i}"));
        let anch = f32s(&st, &format!("anch{i}"));
        assert_eq!(lt.class.len(), tcls.len(), "level {i} rows");
        for r in 0..tcls.len() {
            assert_eq!(lt.class[r] as i64, tcls[r], "level {i} row {r} class");
            let idx: Vec<i64> = lt.indices[r].iter().map(|&v| v as i64).collect();
            assert_eq!(idx, indices[4 * r..4 * r + 4].to_vec(), "level {i} row {r} indices");
            for k in 0..4 {
                assert!(
                    (lt.tbox[r][k] - tbox[4 * r + k] as f64).abs() < 1e-5,
                    "level {i} row {r} tbox"
                );
            }
            for k in 0..2 {
                assert!(
                    (lt.anchor[r][k] - anch[2 * r + k] as f64).abs() < 1e-6,
                    "level {i} row {r} anchor"
                );
            }
        }
    }

    let p: Vec<Vec<f32>> = ["p3", "p4", "p5"].iter().map(|n| f32s(&st, n)).collect();
    let outputs: Vec<LevelOutput> = p
        .iter()
        .zip(&grids)
        .map(|(data, &(nx, ny))| LevelOutput {
            data,
            bs: 2,
            na: 3,
            ny,
            nx,
            no: 8,
        })
        .collect();
    let config = LossConfig::scratch_low(3, 3, 320);
    assert!((config.cls_gain - 0.01875).abs() < 1e-15 && (config.obj_gain - 0.25).abs() < 1e-15);
    let loss = compute_loss(&outputs, &targets, &anchors, &config);
    // Float64 maths on the float32 inputs: compare with the float64 reference to 1e-9 relative
    // (and with the float32 one to the README's 1e-5).
    for (ours, name) in [
        (loss.lbox, "lbox"),
        (loss.lobj, "lobj"),
        (loss.lcls, "lcls"),
        (loss.total, "loss"),
    ] {
        let want = f64s(&st, &format!("{name}_f64"))[0];
        assert!(
            ((ours - want) / want).abs() < 1e-9,
            "{name}: {ours} vs {want} (float64)"
        );
        let want32 = f32s(&st, name)[0] as f64;
        assert!(
            ((ours - want32) / want32).abs() < 1e-5,
            "{name}: {ours} vs {want32} (float32)"
        );
    }
    // The training path's loss (with its gradient) on the same predictions, converted from
    // ComputeLoss's [bs, na, ny, nx, no] to the head's [bs, na * no, ny, nx] layout.
    let heads: Vec<gy_detect::train::Batch> = p
        .iter()
        .zip(&grids)
        .map(|(data, &(nx, ny))| {
            let mut b = gy_detect::train::Batch::zeros(2, 24, ny, nx);
            let plane = ny * nx;
            for i in 0..2 {
                for a in 0..3 {
                    for cell in 0..plane {
                        for o in 0..8 {
                            b.data[((i * 3 + a) * 8 + o) * plane + cell] = data[((i * 3 + a) * plane + cell) * 8 + o];
                        }
                    }
                }
            }
            b
        })
        .collect();
    let inputs: Vec<(&gy_detect::train::Batch, usize, usize)> = heads.iter().map(|b| (b, 3, 8)).collect();
    let (train_loss, grads) = gy_detect::train::loss_grad::loss_and_grad(&inputs, &targets, &anchors, &config);
    for (ours, name) in [
        (train_loss.lbox, "lbox"),
        (train_loss.lobj, "lobj"),
        (train_loss.lcls, "lcls"),
        (train_loss.total, "loss"),
    ] {
        let want = f64s(&st, &format!("{name}_f64"))[0];
        assert!(
            ((ours - want) / want).abs() < 1e-9,
            "training loss {name}: {ours} vs {want}"
        );
    }
    assert!(grads.iter().all(|g| g.data.iter().all(|v| v.is_finite())));
}

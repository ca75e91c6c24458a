//! mAP as YOLOv5 v7.0's val.py computes it, against ../shared/fixtures/train/map_fixture.json
//! (made with val.py's process_batch and ap_per_class; see that folder's README).

use gy_detect::metrics::{evaluate, match_predictions, Box2, Label, Prediction};
use serde_json::Value;

fn fixture() -> Option<Value> {
    let path = gy_testdata::shared!("fixtures/train/map_fixture.json")?;
    Some(serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap())
}

/// One fixture image: its predictions (NMS order), labels and val.py's `correct` matrix.
type FixtureImage = (Vec<Prediction>, Vec<Label>, Vec<Vec<bool>>);

fn images(f: &Value) -> Vec<FixtureImage> {
    f["images"]
        .as_array()
        .unwrap()
        .iter()
        .map(|im| {
            let n = |v: &Value| v.as_f64().unwrap();
            let labels = im["gt"]
                .as_array()
                .unwrap()
                .iter()
                .map(|g| Label {
                    class: g[0].as_u64().unwrap() as usize,
                    bbox: Box2 {
                        x1: n(&g[1]),
                        y1: n(&g[2]),
                        x2: n(&g[3]),
                        y2: n(&g[4]),
                    },
                })
                .collect();
            let predictions = im["pred"]
                .as_array()
                .unwrap()
                .iter()
                .map(|p| Prediction {
                    bbox: Box2 {
                        x1: n(&p[0]),
                        y1: n(&p[1]),
                        x2: n(&p[2]),
                        y2: n(&p[3]),
                    },
                    conf: n(&p[4]),
                    class: p[5].as_u64().unwrap() as usize,
                })
                .collect();
            let correct = im["correct"]
                .as_array()
                .map(|rows| {
                    rows.iter()
                        .map(|r| {
                            r.as_array()
                                .unwrap()
                                .iter()
                                .map(|v| v.as_u64() == Some(1) || v.as_bool() == Some(true))
                                .collect()
                        })
                        .collect()
                })
                .unwrap_or_default();
            (predictions, labels, correct)
        })
        .collect()
}

#[test]
fn true_positives_match_process_batch_exactly() {
    let Some(f) = fixture() else { return };
    let all = images(&f);
    let compared: usize = all.iter().map(|(_, _, c)| c.len()).sum();
    let true_at_05: usize = all.iter().flat_map(|(_, _, c)| c.iter()).filter(|row| row[0]).count();
    assert_eq!(compared as u64, f["expected"]["n_pred"].as_u64().unwrap());
    assert_eq!(
        true_at_05 as u64,
        f["expected"]["n_pred_correct_at_0.5"].as_u64().unwrap()
    );
    for (k, (predictions, labels, correct)) in all.iter().enumerate() {
        let ours = match_predictions(predictions, labels);
        assert_eq!(ours.len(), correct.len(), "image {k}");
        for (j, (a, b)) in ours.iter().zip(correct).enumerate() {
            assert_eq!(a.to_vec(), *b, "image {k}, prediction {j}");
        }
    }
}

#[test]
fn ap_p_r_and_map_match_ap_per_class() {
    let Some(f) = fixture() else { return };
    let data: Vec<(Vec<Prediction>, Vec<Label>)> = images(&f).into_iter().map(|(p, l, _)| (p, l)).collect();
    let m = evaluate(&data);
    let e = &f["expected"];
    let close = |a: f64, b: &Value, what: &str| {
        let b = b.as_f64().unwrap();
        assert!((a - b).abs() <= 1e-12, "{what}: {a} vs {b}");
    };
    close(m.mp, &e["mp"], "mp");
    close(m.mr, &e["mr"], "mr");
    close(m.map50, &e["map50"], "map50");
    close(m.map, &e["map"], "map");
    assert_eq!(m.max_f1_index as u64, e["maxF1_index"].as_u64().unwrap());
    for (ci, c) in m.per_class.iter().enumerate() {
        assert_eq!(c.class as u64, e["classes"][ci].as_u64().unwrap());
        assert_eq!(c.n_gt as u64, e["n_gt_per_class"][ci].as_u64().unwrap());
        close(c.p, &e["P"][ci], "P");
        close(c.r, &e["R"][ci], "R");
        close(c.f1, &e["F1"][ci], "F1");
        close(c.ap50, &e["AP50"][ci], "AP50");
        close(c.ap, &e["AP"][ci], "AP");
        for k in 0..10 {
            close(c.ap_per_iou[k], &e["AP_per_iou"][ci][k], "AP per IoU");
        }
        close(c.tp, &e["tp_at_maxF1"][ci], "tp");
        close(c.fp, &e["fp_at_maxF1"][ci], "fp");
    }
}

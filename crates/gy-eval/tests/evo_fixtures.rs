//! evo 1.38.1's own numbers for the trajectories in ../shared/fixtures/eval (see its README for
//! the evo options behind each block), reproduced to 1e-6 relative — in practice to ~1e-12.

use gy_eval::{ape, rpe, Alignment, ApeOptions, DeltaUnit, EvalResult, PoseRelation, RpeOptions};
use gy_io::{StampOrder, Trajectory};
use serde_json::Value;

fn check(result: &EvalResult, expected: &Value, what: &str, worst: &mut f64) {
    let s = &result.stats;
    for (key, ours) in [
        ("rmse", s.rmse),
        ("mean", s.mean),
        ("median", s.median),
        ("std", s.std),
        ("min", s.min),
        ("max", s.max),
        ("sse", s.sse),
    ] {
        let evo = expected[key].as_f64().unwrap_or_else(|| panic!("{what}: no {key}"));
        let rel = (ours - evo).abs() / evo.abs().max(1e-300);
        *worst = worst.max(rel);
        assert!(rel <= 1e-6, "{what} {key}: ours {ours} evo {evo} (relative {rel:e})");
    }
    if let Some(n) = expected.get("n") {
        assert_eq!(result.pairs() as u64, n.as_u64().unwrap(), "{what}: number of pairs");
    }
}

#[test]
fn every_fixture_case_matches_evo() {
    let Some(dir) = gy_testdata::shared!("fixtures/eval") else {
        return;
    };
    let expected: Value = serde_json::from_str(&std::fs::read_to_string(dir.join("expected.json")).unwrap()).unwrap();
    let mut worst = 0.0f64;
    let mut cases = 0;
    for (est_name, block) in expected.as_object().unwrap() {
        let (reference, _) =
            Trajectory::read_tum_with(dir.join(block["ref"].as_str().unwrap()), StampOrder::AllowRepeats).unwrap();
        let estimate = Trajectory::read_tum(dir.join(est_name)).unwrap();
        for (case, numbers) in block.as_object().unwrap() {
            let result = match case.as_str() {
                "ref" => continue,
                "pairs" => {
                    let r = ape(&reference, &estimate, &ApeOptions::default()).unwrap();
                    assert_eq!(
                        r.pairs() as u64,
                        numbers.as_u64().unwrap(),
                        "{est_name}: associated poses"
                    );
                    continue;
                }
                "ape_trans_none" => ape(&reference, &estimate, &ApeOptions::default()),
                "ape_trans_se3" => ape(
                    &reference,
                    &estimate,
                    &ApeOptions {
                        alignment: Alignment::Se3,
                        ..Default::default()
                    },
                ),
                "ape_trans_sim3" => ape(
                    &reference,
                    &estimate,
                    &ApeOptions {
                        alignment: Alignment::Sim3,
                        ..Default::default()
                    },
                ),
                "ape_angle_deg_se3" => ape(
                    &reference,
                    &estimate,
                    &ApeOptions {
                        alignment: Alignment::Se3,
                        relation: PoseRelation::RotationAngleDeg,
                        ..Default::default()
                    },
                ),
                rpe_case => {
                    let (relation, delta, unit) = match rpe_case {
                        "rpe_trans_1f" => (PoseRelation::TranslationPart, 1.0, DeltaUnit::Frames),
                        "rpe_angle_deg_1f" => (PoseRelation::RotationAngleDeg, 1.0, DeltaUnit::Frames),
                        "rpe_trans_10f" => (PoseRelation::TranslationPart, 10.0, DeltaUnit::Frames),
                        "rpe_trans_1m" => (PoseRelation::TranslationPart, 1.0, DeltaUnit::Meters),
                        "rpe_angle_deg_1m" => (PoseRelation::RotationAngleDeg, 1.0, DeltaUnit::Meters),
                        other => panic!("fixture case {other} is not known to this test"),
                    };
                    rpe(
                        &reference,
                        &estimate,
                        &RpeOptions {
                            alignment: Alignment::Se3,
                            relation,
                            delta,
                            delta_unit: unit,
                            ..Default::default()
                        },
                    )
                }
            }
            .unwrap();
            check(&result, numbers, &format!("{est_name} {case}"), &mut worst);
            cases += 1;
        }
    }
    assert!(cases >= 20, "only {cases} cases checked");
    eprintln!("{cases} evo cases reproduced; worst relative difference {worst:e}");
}

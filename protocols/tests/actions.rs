//! The plan gives each expanded step one `Action`, the step's own stop conditions and sample
//! rate, and a label from the action where the step has none.

mod common;

use biax_protocols::plan::Action;

#[test]
fn each_plan_step_is_one_action() {
    let plan = common::plan(&common::with_steps(
        r#"[ { "new_specimen": {} },
             { "approach": { "plates": ["x_minus", "x_plus"], "speed_m_per_s": 0.001, "contact_force_n": 2.0 } },
             { "repeat": { "times": 2, "steps": [
                 { "compact": { "axis": "y", "drive": { "mode": "velocity", "speed_m_per_s": 0.001 } }, "until": { "strain": 0.01 } },
                 { "label": "rest", "hold": { "duration_s": 1.0 }, "sample_rate_hz": 5.0 } ] } },
             { "unload": { "axis": "y", "rate_pa_per_s": 100.0, "to_stress_pa": 0.0 } } ]"#,
    ));
    let kinds: Vec<&str> = plan
        .steps
        .iter()
        .map(|s| match &s.action {
            Action::NewSpecimen(_) => "new_specimen",
            Action::Approach(_) => "approach",
            Action::Move(_) => "move",
            Action::Compact(_) => "compact",
            Action::Hold(_) => "hold",
            Action::Unload(_) => "unload",
            Action::Path(_) => "path",
        })
        .collect();
    assert_eq!(
        kinds,
        [
            "new_specimen",
            "approach",
            "compact",
            "hold",
            "compact",
            "hold",
            "unload"
        ]
    );
    let labels: Vec<&str> = plan.steps.iter().map(|s| s.label.as_str()).collect();
    assert_eq!(
        labels,
        [
            "new specimen",
            "approach",
            "compact y",
            "rest",
            "compact y",
            "rest",
            "unload y"
        ]
    );
    assert_eq!(plan.steps[2].until.strain, Some(0.01));
    assert_eq!(plan.steps[5].sample_rate_hz, Some(5.0));
    assert!(plan.fills_the_box());
}

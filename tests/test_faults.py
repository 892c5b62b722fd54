"""--inject parsing: the names and keys of DESIGN §8, typed values, clear errors."""

from __future__ import annotations

import pytest

from wiring_bt.errors import UserError
from wiring_bt.faults import FAULTS, FaultPlan, Scope, parse_fault, parse_plan

DESIGN_FAULTS = {
    "bad_grasp",
    "grasp_slip",
    "detection_miss",
    "terminal_displaced",
    "hole_misaligned",
    "wire_bent",
    "tactile_dropout",
    "camera_blackout",
    "unreachable_target",
    "rope_tangle",
    "collision",
}


def test_the_fault_names_are_those_of_the_design() -> None:
    assert set(FAULTS) == DESIGN_FAULTS


def test_values_are_typed() -> None:
    fault = parse_fault("hole_misaligned:mm=1.5,deg=-3,terminal=X1.2")
    assert dict(fault.params) == {"mm": 1.5, "deg": -3.0, "terminal": "X1.2"}
    assert parse_fault("detection_miss:views=4").params["views"] == 4
    assert str(parse_fault("bad_grasp:wire=W1,attempt=1")) == "bad_grasp:wire=W1,attempt=1"


def test_wire_and_attempt_limit_a_fault() -> None:
    plan = parse_plan(["bad_grasp:wire=W1,attempt=1", "camera_blackout:camera=hand"])
    assert len(plan.active("bad_grasp", Scope(wire="W1", attempt=1))) == 1
    assert plan.active("bad_grasp", Scope(wire="W1", attempt=2)) == []
    assert plan.active("bad_grasp", Scope(wire="W2", attempt=1)) == []
    assert plan.active("bad_grasp", Scope(attempt=1)) == [], "a wire= limit needs that wire in scope"
    assert len(plan.active("bad_grasp", Scope(wire="W1"))) == 1, "no retry: the one try is attempt 1"
    assert len(plan.active("bad_grasp", Scope(wire="W2", attempt=2), wire="W1", attempt=1)) == 1
    assert len(plan.active("camera_blackout", Scope(wire="W9", attempt=7))) == 1
    assert plan.as_list() == [
        {"name": "bad_grasp", "wire": "W1", "attempt": 1},
        {"name": "camera_blackout", "camera": "hand"},
    ]


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("bad_grap", "--inject bad_grap: unknown fault 'bad_grap' (did you mean 'bad_grasp'?)"),
        (
            "bad_grasp:wir=W1",
            "fault 'bad_grasp' has no key 'wir' (did you mean 'wire'?) (accepted: wire, attempt, mode)",
        ),
        ("detection_miss:views=many", "detection_miss.views: expected an integer, got 'many'"),
        ("detection_miss:views=0", "detection_miss.views: 0 is below the minimum 1"),
        ("camera_blackout:camera=hnd", "'hnd' is not one of hand, side, top (did you mean 'hand'?)"),
        ("wire_bent:shape", "expected k=v, got 'shape'"),
        ("grasp_slip:mm=1,mm=2", "key 'mm' given twice"),
        ("rope_tangle:wire=W1", "fault 'rope_tangle' has no key 'wire' (accepted: no keys)"),
        ("terminal_displaced:mm=nan", "terminal_displaced.mm: expected a finite number, got 'nan'"),
        ("terminal_displaced:mm=1e9", "terminal_displaced.mm: 1000000000.0 is above the maximum 30"),
        ("grasp_slip:mm=inf", "expected a finite number"),
        ("terminal_displaced:attempt=1", "shapes the world as the scene is built, so it cannot be limited to one try"),
        ("hole_misaligned:attempt=2", "cannot be limited to one try"),
        ("hole_misaligned:wire=W2", "fault 'hole_misaligned' has no key 'wire' (accepted: terminal, mm, deg)"),
        ("hole_misaligned:mm=0", "would leave the hole where it is"),
        ("wire_bent:attempt=1", "cannot be limited to one try"),
        ("unreachable_target:attempt=1", "cannot be limited to one try"),
    ],
)
def test_bad_fault_specs_name_what_is_wrong(spec: str, message: str) -> None:
    with pytest.raises(UserError) as info:
        parse_fault(spec)
    assert message in str(info.value)


def test_a_hand_in_the_arm_s_path_applies_to_the_reshape_scene_and_a_wire_fault_does_not() -> None:
    from sim.faults import check_plan
    from sim.scene import load_scene_file

    reshape = load_scene_file("reshape")
    check_plan(FaultPlan([parse_fault("collision")]), reshape)  # the fingers carry the rope
    with pytest.raises(UserError, match=r"scene 'reshape' has no wires or terminals: cannot apply bad_grasp"):
        check_plan(FaultPlan([parse_fault("bad_grasp")]), reshape)

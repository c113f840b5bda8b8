"""README's fault table and the code's are one table: every condition and fault key has a row."""

import dataclasses
import re
from pathlib import Path

from companion.safety.fault_table import FAULT_TABLE, RULES, Action, Condition
from emulator.faults.schedule import FaultSpec

README = Path(__file__).resolve().parents[1] / "README.md"


def _table_rows() -> list[str]:
    text = README.read_text()
    start = text.index("### The fault table")
    rows = [line for line in text[start:].splitlines() if line.startswith("| ")]
    return rows[1:]  # after the header (the separator starts with '|-')


def test_every_condition_has_exactly_one_rule_and_every_action_is_used():
    assert len(FAULT_TABLE) == len(Condition) == len(RULES)
    used = {rule.action for rule in FAULT_TABLE}
    assert used == set(Action)


def test_readme_names_every_condition_of_the_fault_table():
    cells = " ".join(row.split("|")[1] for row in _table_rows())
    named = set(re.findall(r"`([A-Z_]+)`", cells))
    # "_LONG" and "GEOFENCE_*" rows name a family: expand them to their members.
    families = {"GEOFENCE_*": {c.name for c in Condition if c.name.startswith("GEOFENCE_")}}
    for row in _table_rows():
        first = row.split("|")[1]
        for base in re.findall(r"`([A-Z_]+)`, `_LONG`", first):
            named.add(f"{base}_LONG")
        if "SHUTDOWN_*" in first:
            named |= {"SHUTDOWN_ENGAGED", "SHUTDOWN_RELEASED"}
    named |= families["GEOFENCE_*"] if "GEOFENCE_*" in cells else set()
    named |= (
        {"SETPOINT_FAILED", "HOLD_FAILED", "LAND_FAILED"} if "command failed" in cells else set()
    )
    missing = {c.name for c in Condition} - named
    assert not missing, f"README's fault table lacks {sorted(missing)}"


def test_readme_has_a_row_for_every_faults_key_of_the_spec():
    cells = " ".join(row.split("|")[1] for row in _table_rows())
    keys = {f.name for f in dataclasses.fields(FaultSpec)}
    missing = {k for k in keys if f"`{k}`" not in cells}
    assert not missing, f"README's fault table lacks {sorted(missing)}"


def test_each_rule_says_where_it_is_implemented():
    for rule in FAULT_TABLE:
        assert rule.where and rule.timing, rule

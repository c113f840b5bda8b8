"""Writes the per-UAV part of rover_link/coopland.dbc: every frame a UAV may send, described.

Each UAV sends its status at 0x200 + id and its SecOC authenticator at 0x400 + id (CAN
nodes must never share an identifier), so a DBC that lists only the base messages leaves
`cantools decode` printing "Unknown frame id 514". This script expands the base messages
(UavStatus at 0x200, UavAuth at 0x400) into one copy per UAV id 1..255, appended to the
hand-written part (everything before "BO_ 513 UavStatus1"); tests/test_dbc.py fails if the
file and this output ever differ.

    python scripts/dbc_per_uav.py          # rewrite the generated part in place
"""

from __future__ import annotations

import sys
from pathlib import Path

DBC = Path(__file__).resolve().parents[1] / "rover_link" / "coopland.dbc"
FIRST = "BO_ 513 UavStatus1:"
MAX_UAV = 255
STATUS_CYCLE_MS = 200
AUTH_CYCLE_MS = 200


def generated() -> str:
    lines: list[str] = []
    for uav in range(1, MAX_UAV + 1):
        lines += [
            "",
            f"BO_ {0x200 + uav} UavStatus{uav}: 8 Uav",
            ' SG_ UavId : 0|8@1+ (1,0) [1|255] "" Rover',
            ' SG_ Phase : 8|8@1+ (1,0) [0|8] "" Rover',
            ' SG_ Seq : 16|16@1+ (1,0) [0|65535] "" Rover',
            ' SG_ TimestampMs : 32|32@1+ (1,0) [0|4294967295] "ms" Rover',
            "",
            f"BO_ {0x400 + uav} UavAuth{uav}: 8 Uav",
            ' SG_ Count : 0|4@1+ (1,1) [1|16] "" Rover',
            ' SG_ Index : 4|4@1+ (1,0) [0|15] "" Rover',
            ' SG_ Chunk : 8|56@1+ (1,0) [0|72057594037927935] "" Rover',
        ]
    lines += [""]
    for uav in range(1, MAX_UAV + 1):
        lines.append(f'BA_ "GenMsgCycleTime" BO_ {0x200 + uav} {STATUS_CYCLE_MS};')
        lines.append(f'BA_ "GenMsgCycleTime" BO_ {0x400 + uav} {AUTH_CYCLE_MS};')
    for uav in range(1, MAX_UAV + 1):
        lines.append(
            f'VAL_ {0x200 + uav} Phase 0 "WAITING" 1 "APPROACHING" 2 "LANDING" '
            '3 "LANDED" 4 "TAKING_OFF" 5 "ABORTED" 6 "DONE" 7 "IDLE" '
            '8 "HANDED_OVER" ;'
        )
    return "\n".join(lines[1:]) + "\n"


def expanded(text: str) -> str:
    """``text`` with its generated part (from ``FIRST`` to the end) made anew."""
    head = text.split(FIRST, 1)[0].rstrip("\n")
    return head + "\n\n\n" + generated()


if __name__ == "__main__":
    DBC.write_text(expanded(DBC.read_text()))
    sys.exit(0)

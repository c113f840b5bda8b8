"""The Foxglove layout that opens a flight log (or the live view) on a useful view.

Why generated: Foxglove's layout files are JSON written by the app; built
here with the SDK's own layout model (``foxglove.layouts``), every panel
and setting is one Foxglove knows, and the committed file
(``docs/foxglove/coopland-layout.json``) is held to this code by a test.

The view, for UAV 1 (``--uav`` for another): the 3D scene following the UAV
(rover, pad, UAV, estimated pad, camera image in the scene), the camera with
the detection and the predicted pad drawn on it, the errors the controller
flies on over time, the automaton's and the autopilot's modes and the
rover's flag, the map, and the service's log lines.

``python -m companion.flight_log.foxglove_layout [--uav N] > layout.json``
(needs the ``foxglove-sdk`` package: ``pip install coopland[live]``).
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence

import foxglove.layouts as fl

ERROR_AXES = (("e_x (forward)", 0), ("e_y (left)", 2), ("e_z (up)", 4))


def layout(uav_id: int = 1) -> fl.Layout:
    u = f"/uav{uav_id}"
    scene = fl.ThreeDeePanel(
        title=f"scene (following uav{uav_id})",
        config=fl.ThreeDeeConfig(follow_tf=f"uav{uav_id}", fixed_frame="world"),
    )
    camera = fl.ImagePanel(
        title=f"uav{uav_id} camera: detection (green), predicted pad (yellow)",
        config=fl.ImageConfig(
            image_mode=fl.ImageModeConfig(
                image_topic=f"{u}/frame",
                calibration_topic=f"{u}/camera_info",
                annotations={f"{u}/frame/annotations": fl.ImageAnnotationSettings(visible=True)},
            )
        ),
    )
    errors = fl.PlotPanel(
        title="error state X (reference − UAV, heading frame, m)",
        config=fl.PlotConfig(
            paths=[
                fl.PlotSeries(value=f"{u}/command.error_state[{i}]", label=label)
                for label, i in ERROR_AXES
            ],
            show_legend=True,
        ),
    )
    modes = fl.StateTransitionsPanel(
        title="modes",
        config=fl.StateTransitionsConfig(
            paths=[
                fl.StateTransitionsSeries(value=f"{u}/command.mode", label="automaton"),
                fl.StateTransitionsSeries(value=f"{u}/telemetry.flight_mode", label="PX4"),
                fl.StateTransitionsSeries(value=f"{u}/flag.safe", label="rover: safe"),
                fl.StateTransitionsSeries(value=f"{u}/estimate.valid", label="estimate valid"),
            ]
        ),
    )
    where = fl.MapPanel(title="map", config=fl.MapConfig(follow_topic=f"{u}/location"))
    lines = fl.LogPanel(title="service log", config=fl.LogConfig(topic_to_render="/log"))

    def column(*items: tuple[float, fl.Content]) -> fl.SplitContainer:
        return fl.SplitContainer(
            direction="column", items=[fl.SplitItem(proportion=p, content=c) for p, c in items]
        )

    return fl.Layout(
        content=fl.SplitContainer(
            direction="row",
            items=[
                fl.SplitItem(proportion=3, content=column((3, scene), (2, camera))),
                fl.SplitItem(proportion=2, content=column((2, errors), (1, modes), (2, where))),
                fl.SplitItem(proportion=1, content=lines),
            ],
        )
    )


def layout_json(uav_id: int = 1) -> str:
    """The layout as Foxglove imports it, indented for a readable diff."""
    return json.dumps(json.loads(layout(uav_id).to_json()), indent=2) + "\n"


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description="print coopland's Foxglove layout (JSON)")
    parser.add_argument("--uav", type=int, default=1, help="the UAV the view follows")
    print(layout_json(parser.parse_args(argv).uav), end="")


if __name__ == "__main__":
    main()

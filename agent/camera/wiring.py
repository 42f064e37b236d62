"""Wiring the camera into the live agent: ``attach_camera(agent, "sim" | "folder:PATH")``.

Every image goes to the onboard raw log and out on Zenoh as ``/camera/image/compressed``; the
trigger command is served as ``tam/<id>/cmd/camera/trigger``; the camera model (intrinsics and
mount) is recorded as the raw log's ``camera`` metadata (:func:`shared.camera.camera_metadata`).
The caller starts the returned worker after the agent's publisher and closes it before.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from agent.camera.sources import SimCamera, parse_camera_source
from agent.camera.worker import DEFAULT_PERIOD_S, CameraWorker
from shared import camera, msgs
from shared.topics import TOPIC_CAMERA

if TYPE_CHECKING:
    from agent.live.agent import LiveAgent

TRIGGER_COMMAND = "camera/trigger"


def attach_camera(
    agent: LiveAgent,
    spec: str,
    *,
    period_s: float | None = DEFAULT_PERIOD_S,
    clock_offset_s: float | None = None,
) -> CameraWorker:
    """The camera worker for ``agent`` (not started); raises ``CameraSourceError``."""
    simulator = getattr(agent.source, "simulator", None)
    source = parse_camera_source(spec, simulator, clock_offset_s)

    def on_image(msg: msgs.CompressedImage) -> None:
        if agent.recorder is not None:
            agent.recorder.write(TOPIC_CAMERA, msg)
        agent.publisher.put(TOPIC_CAMERA, msg)

    worker = CameraWorker(source, on_image, period_s if source.triggerable else None)
    agent.publisher.add_command(TRIGGER_COMMAND, worker.command_trigger)
    if isinstance(source, SimCamera) and agent.recorder is not None:
        agent.recorder.add_metadata(
            camera.CAMERA_METADATA, camera.camera_metadata(source.intrinsics, source.T_base_camera)
        )
    return worker


def camera_info(worker: CameraWorker) -> dict[str, str] | None:
    """The ``camera`` field for the agent's ``cmd/info`` reply (None if the model is unknown)."""
    source = worker.source
    if isinstance(source, SimCamera):
        return camera.camera_metadata(source.intrinsics, source.T_base_camera)
    return None

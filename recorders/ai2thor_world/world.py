"""The AI2-THOR world: RoomR episodes in the challenge's controller, behind the world protocol.

Resets follow the challenge environment (``RearrangeTHOREnvironment``): reset the scene, pause
physics auto-simulation, teleport the agent to the episode's start, open the openables to their
target (walkthrough) or start (unshuffle) openness, and place the pickupables with
``SetObjectPoses``. Actions map to the controller as the challenge's action space does,
including its snap drop (``drop_held_object_with_snap``).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from recorders.ai2thor_world import adapter, roomr
from recorders.ai2thor_world import controller as ctl
from recorders.protocol import WorldSettings
from splatr_data.errors import ConfigError, WorldError
from splatr_data.types import (
    STAGES,
    Action,
    ActionKind,
    EpisodeSpec,
    ObjectState,
    Observation,
    StepResult,
)

log = logging.getLogger(__name__)

INTERACTIONS = {ActionKind.PICKUP, ActionKind.OPEN, ActionKind.DROP, ActionKind.PUT}


def controller_settings_for(settings: WorldSettings) -> ctl.ControllerSettings:
    """The challenge's controller settings with splatr's camera and step sizes."""
    return ctl.ControllerSettings(
        width=settings.width,
        height=settings.height,
        field_of_view=settings.vfov_deg,
        grid_size=settings.grid_m,
        rotate_step_degrees=settings.rotate_deg,
        render_instance_segmentation=settings.with_segmentation,
    )


def _round_to(value: float, factor: float) -> float:
    return round(value / factor) * factor


class Ai2ThorWorld:
    """RoomR episodes in AI2-THOR 5.0.0 (implements :class:`recorders.protocol.World`).

    ``local_build`` is a Unity build executable or folder (else ``$SPLATR_AI2THOR_BUILD``, else
    ai2thor's cache ``~/.ai2thor/releases``, downloading when online); ``platform`` forces
    "Linux64" or "CloudRendering". The controller starts on the first :meth:`reset`, unless an
    ``ai2thor.controller.Controller`` you started yourself is passed as ``controller``.
    """

    name = "ai2thor"

    def __init__(
        self,
        settings: WorldSettings | None = None,
        *,
        local_build: str | Path | None = None,
        platform: str | None = None,
        controller_settings: ctl.ControllerSettings | None = None,
        roomr_dir: str | Path | None = None,
        controller: Any = None,
    ):
        self.settings = settings if settings is not None else WorldSettings()
        self.controller_settings = controller_settings or controller_settings_for(self.settings)
        if platform is not None and platform not in ctl.PLATFORMS:
            raise ConfigError(f"unknown AI2-THOR platform {platform!r}; expected {ctl.PLATFORMS}")
        self._local_build = local_build
        self._platform = platform
        self._roomr_dir = roomr_dir
        self._controller: Any = controller
        self._episode: roomr.RoomREpisode | None = None
        self._stage: str | None = None
        self._goal_poses: dict[str, roomr.ObjectPose] = {}
        self._ids: dict[str, int] = {}
        self._actions: dict[ActionKind, Callable[[Action], StepResult]] = {
            ActionKind.MOVE_AHEAD: lambda a: self._simple("MoveAhead"),
            ActionKind.MOVE_BACK: lambda a: self._simple("MoveBack"),
            ActionKind.MOVE_LEFT: lambda a: self._simple("MoveLeft"),
            ActionKind.MOVE_RIGHT: lambda a: self._simple("MoveRight"),
            ActionKind.ROTATE_LEFT: lambda a: self._simple(
                "RotateLeft", degrees=self.settings.rotate_deg
            ),
            ActionKind.ROTATE_RIGHT: lambda a: self._simple(
                "RotateRight", degrees=self.settings.rotate_deg
            ),
            ActionKind.LOOK_UP: lambda a: self._simple("LookUp", degrees=self.settings.look_deg),
            ActionKind.LOOK_DOWN: lambda a: self._simple(
                "LookDown", degrees=self.settings.look_deg
            ),
            ActionKind.PICKUP: self._pickup,
            ActionKind.OPEN: self._open,
            ActionKind.DROP: self._drop_with_snap,
            ActionKind.PUT: self._put,
            ActionKind.DONE: lambda a: self._simple("Done", physics=False),
        }

    # --- lifecycle -----------------------------------------------------------------------

    def _ensure_controller(self) -> Any:
        if self._controller is None:
            self._controller = ctl.start_controller(
                self.controller_settings, local_build=self._local_build, platform=self._platform
            )
        return self._controller

    def close(self) -> None:
        if self._controller is not None:
            try:
                self._controller.stop()
            except Exception as exc:  # the Unity process may already be gone
                log.debug("controller stop failed: %s", exc)
            self._controller = None

    def __enter__(self) -> Ai2ThorWorld:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def _event(self) -> Any:
        if self._controller is None or self._controller.last_event is None:
            raise WorldError("the AI2-THOR world has not been reset yet")
        return self._controller.last_event

    def _step(self, action: str, **kwargs: Any) -> Any:
        return self._controller.step(action=action, **kwargs)

    # --- protocol ------------------------------------------------------------------------

    def reset(self, spec: EpisodeSpec, stage: str) -> Observation:
        """Put the RoomR episode's scene in its walkthrough (target) or unshuffle (start) state."""
        if stage not in STAGES:
            raise ConfigError(f"unknown stage {stage!r}; expected one of {STAGES}")
        if spec.world != self.name:
            raise ConfigError(f"episode {spec.episode_id} is for world {spec.world!r}, not ai2thor")
        ep = roomr.episode_from_spec(spec, self._roomr_dir)
        cs = self.controller_settings
        c = self._ensure_controller()
        c.reset(ep.scene)
        if cs.physics_determinism:
            self._step("PausePhysicsAutoSim")
        yaw = ep.agent_rotation_deg
        if cs.force_axis_aligned_start:
            yaw = _round_to(yaw, 90.0) % 360
        x, y, z = ep.agent_position
        self._step(
            "TeleportFull",
            x=x,
            y=y,
            z=z,
            rotation={"x": 0.0, "y": yaw, "z": 0.0},
            horizon=0.0,
            standing=True,
            forceAction=True,
        )
        walkthrough = stage == "walkthrough"
        by_name = {o["name"]: o for o in self._event.metadata["objects"]}
        for i, od in enumerate(ep.openable_data):
            obj = by_name.get(od.name)
            if obj is None:
                raise WorldError(f"{ep.episode_id}: openable {od.name} is not in {ep.scene}")
            # the challenge steps physics after every opening in the walkthrough, after the
            # last one when shuffling
            physics = walkthrough or i == len(ep.openable_data) - 1
            self._step(
                "OpenObject",
                objectId=obj["objectId"],
                openness=od.target_openness if walkthrough else od.start_openness,
                forceAction=True,
                **(cs.physics_kwargs() if physics else {}),
            )
        poses = ep.target_poses if walkthrough else ep.starting_poses
        event = self._step(
            "SetObjectPoses",
            objectPoses=[p.to_thor() for p in poses],
            placeStationary=False,
            enablePhysicsJitter=True,
            forceRigidbodySleep=True,
            skipMoveable=True,
        )
        if not event.metadata["lastActionSuccess"]:
            raise WorldError(
                f"{ep.episode_id}: SetObjectPoses failed: {event.metadata.get('errorMessage')}"
            )
        self._episode, self._stage = ep, stage
        self._goal_poses = {p.name: p for p in ep.target_poses}
        self._ids = adapter.instance_ids(event.metadata)
        return self.observe()

    def observe(self) -> Observation:
        return adapter.observation(self._event)

    def step(self, action: Action) -> StepResult:
        if self._stage is None:
            raise WorldError("reset the AI2-THOR world before stepping it")
        if action.kind in INTERACTIONS and self._stage == "walkthrough":
            return StepResult(False, f"{action.kind.value} is not allowed in the walkthrough phase")
        return self._actions[action.kind](action)

    @property
    def held_object(self) -> str | None:
        if self._controller is None or self._controller.last_event is None:
            return None
        obj = self._held_metadata()
        return None if obj is None else str(obj["name"])

    def object_states(self) -> list[ObjectState]:
        return adapter.object_states(self._event.metadata)

    def segmentation(self) -> np.ndarray | None:
        if not self.settings.with_segmentation:
            return None
        return adapter.segmentation(self._event, self._ids)

    def segmentation_names(self) -> dict[int, str]:
        return {i: n for n, i in self._ids.items()}

    # --- actions ---------------------------------------------------------------------------

    def _result(self, event: Any, ok_message: str = "") -> StepResult:
        md = event.metadata
        if md["lastActionSuccess"]:
            return StepResult(True, ok_message)
        return StepResult(False, md.get("errorMessage") or f"{md.get('lastAction')} failed")

    def _simple(self, thor_action: str, *, physics: bool = True, **kwargs: Any) -> StepResult:
        extra = self.controller_settings.physics_kwargs() if physics else {}
        return self._result(self._step(thor_action, **kwargs, **extra))

    @staticmethod
    def _pixel(action: Action) -> tuple[float, float] | None:
        if action.x is None or action.y is None:
            return None
        if not (0.0 <= action.x <= 1.0 and 0.0 <= action.y <= 1.0):
            return None
        return float(action.x), float(action.y)

    def _held_metadata(self) -> dict[str, Any] | None:
        md = self._event.metadata
        inv = md.get("inventoryObjects") or []
        if not inv:
            return None
        held_id = inv[0]["objectId"]
        return next((o for o in md["objects"] if o["objectId"] == held_id), None)

    def _pickup(self, action: Action) -> StepResult:
        xy = self._pixel(action)
        if xy is None:
            return StepResult(False, "pickup needs a pixel x, y in [0, 1]")
        if self._held_metadata() is not None:
            return StepResult(False, "already holding an object")
        event = self._step(
            "PickupObject", x=xy[0], y=xy[1], **self.controller_settings.physics_kwargs()
        )
        return self._result(event)

    def _open(self, action: Action) -> StepResult:
        xy = self._pixel(action)
        if xy is None:
            return StepResult(False, "open needs a pixel x, y in [0, 1]")
        openness = 1.0 if action.openness is None else float(action.openness)
        if not 0.0 <= openness <= 1.0:
            return StepResult(False, f"openness {openness} is not in [0, 1]")
        physics = self.controller_settings.physics_kwargs()
        if openness == 0.0:
            return self._result(self._step("CloseObject", x=xy[0], y=xy[1], **physics))
        return self._result(
            self._step("OpenObject", x=xy[0], y=xy[1], openness=openness, **physics)
        )

    def _put(self, action: Action) -> StepResult:
        if self._held_metadata() is None:
            return StepResult(False, "not holding an object")
        xy = self._pixel(action)
        if xy is None:
            return StepResult(False, "AI2-THOR puts objects at an image pixel x, y in [0, 1] only")
        return self._result(
            self._step("PutObject", x=xy[0], y=xy[1], **self.controller_settings.physics_kwargs())
        )

    def _interactable_poses(self, held: dict[str, Any], goal: roomr.ObjectPose) -> list[dict]:
        """Agent poses from which the held object, placed at its goal pose, is interactable
        (``GetInteractablePoses``), computed afresh on every drop as the challenge does when
        validating and testing (``force_cache_reset=True``)."""
        gp = {"x": goal.position[0], "y": goal.position[1], "z": goal.position[2]}
        gr = {"x": goal.rotation[0], "y": goal.rotation[1], "z": goal.rotation[2]}
        self._step(
            "TeleportObject",
            objectId=held["objectId"],
            rotation=gr,
            **gp,
            forceAction=True,
            allowTeleportOutOfHand=True,
            forceKinematic=True,
        )
        event = self._step("GetInteractablePoses", objectId=held["objectId"])
        poses = list(event.metadata.get("actionReturn") or [])
        self._step("PickupObject", objectId=held["objectId"], forceAction=True)
        return poses

    def _drop_with_snap(self, action: Action) -> StepResult:
        """The challenge's ``drop_held_object_with_snap``: if the agent stands where the held
        object's goal pose is interactable (and looks the same way), the object is teleported
        there; otherwise it is put in the nearest visible receptacle, or dropped ahead."""
        held = self._held_metadata()
        if held is None:
            return StepResult(False, "not holding an object")
        self._step("MakeObjectBreakable", objectId=held["objectId"])
        md = self._event.metadata
        agent = md["agent"]
        goal = self._goal_poses.get(held["name"])
        if goal is not None:

            def key(p: dict[str, Any]) -> tuple:
                return (
                    round(p["x"], 2),
                    round(p["y"], 2),
                    round(p["z"], 2),
                    int(_round_to(p["rotation"], 90)) % 360,
                    int(bool(p["standing"])),
                    round(p["horizon"]),
                )

            here = key(
                {
                    **agent["position"],
                    "rotation": agent["rotation"]["y"],
                    "standing": agent.get("isStanding", True),
                    "horizon": agent["cameraHorizon"],
                }
            )
            if any(key(p) == here for p in self._interactable_poses(held, goal)):
                gx, gy, gz = goal.position
                self._step(
                    "TeleportObject",
                    objectId=held["objectId"],
                    rotation={"x": goal.rotation[0], "y": goal.rotation[1], "z": goal.rotation[2]},
                    positions=[
                        {"x": gx + 0.001 * dx, "y": gy + 0.001 * dy, "z": gz + 0.001 * dz}
                        for dx in (0, -1, 1)
                        for dz in (0, -1, 1)
                        for dy in (0, 1, 2)
                    ],
                    forceKinematic=True,
                    allowTeleportOutOfHand=True,
                    makeUnbreakable=True,
                )
                if self._held_metadata() is None:
                    return StepResult(True, f"{held['name']} snapped to its goal pose")
        physics = self.controller_settings.physics_kwargs()
        receptacles = sorted(
            (o for o in md["objects"] if o.get("visible") and o.get("receptacle")),
            key=lambda o: (o.get("distance", 0.0), o["objectId"]),
        )
        for r in receptacles:
            if self._step("PutObject", objectId=r["objectId"], **physics).metadata[
                "lastActionSuccess"
            ]:
                return StepResult(False, f"not at a snap position; put in {r['name']}")
        self._step(
            "DropHeldObjectAhead",
            forceAction=True,
            autoSimulation=False,
            **({**physics, "actionSimulationSeconds": 1.5} if physics else {}),
        )
        return StepResult(False, "not at a snap position; dropped ahead")

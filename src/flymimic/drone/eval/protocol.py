"""The thesis's closed-loop (online) test protocol (Closed-loop Testing, Tables 5.1 and 5.2).

Start. The drone is placed about ``distance`` m (10 m in Table 5.1; 10, 20, 30, 45 m in the
range test of Table 5.2) from the target — the red camping chair — with the target in
view; flights cycle through left / centre / right starting positions of the target in the
image, each at a slightly different altitude, so n flights are balanced. The approach
bearing comes from the scene (``approach_heading_deg``). A flight's seed alone fixes its
start jitter, scene sample and wind.

Clear starts. The scene keeps the start-to-target corridor free of objects (scene.py); where
a start is still blocked — the drone's body inside a solid, or a solid between the camera
and the target's centre — the start is drawn again, from the flight's seed and the draw's
number (``start_pose``'s ``draw``), until one is clear; ``FlightResult.start_redraws`` says
how many draws were passed over.

Scoring, per control step with the true distance and the target's place in the image:

- success: within ``success_radius`` (2 m) with the target centred, continuously for
  ``hold_s`` (10 s);
- lost_target: the target out of view for longer than ``lost_grace_s`` (the thesis's
  "exit of the target from the range of view without possibility of recovery");
- timeout: no hold under way by ``reach_timeout_s`` (30 s: the policy "maintaining the
  drone in a stable position with the target in sight but with no intent of flying
  towards it"); a hold begun before the deadline may still finish;
- crash: into the target (closer than its radius), the ground (below ``min_altitude``) or
  a solid obstacle (the drone's body sphere touching a tree, a building, a chair...:
  ``WorldConfig.body_radius``, world/obstacles.py); ``FlightResult.hit`` names which
  (``"target"``, ``"ground"`` or the obstacle's kind).
"""

from __future__ import annotations

import json
import sys
import time
import uuid
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from flymimic.common.executors import Executor, Kind, map_with_files
from flymimic.common.files import atomic_write_json, atomic_write_text
from flymimic.drone.policies.base import Policy, truth_of
from flymimic.drone.world.drone_world import DroneWorld, Start, WorldConfig
from flymimic.drone.world.lookalike import lookalike_centres
from flymimic.drone.world.scene import SceneSpec, load_scene, sample_range

SLOTS = ("left", "centre", "right")
OUTCOMES = ("success", "lost_target", "timeout", "crash")


@dataclass
class ProtocolConfig:
    distance: float = 10.0  # m, Table 5.1; the range test uses 10, 20, 30, 45 (Table 5.2)
    distance_jitter: float = 0.05  # fraction: "a distance of about 10 meters"
    success_radius: float = 2.0  # m, "stabilize the drone in a radius of 2 meters"
    hold_s: float = 10.0  # "maintain the target in the center of the frame for 10 seconds"
    reach_timeout_s: float = 30.0  # "fails to reach the target in under 30 seconds" (from 10 m)
    # The thesis gives no deadline for the range test; ours scales with the start distance,
    # 30 s x max(1, d / 10 m), so a 45 m start gets 135 s. False: always reach_timeout_s.
    timeout_scales_with_distance: bool = True
    lost_grace_s: float = 2.0  # out of view longer than this counts as not recovered
    centre_tolerance: tuple[float, float] = (0.3, 0.5)  # |offset| (right, down), half-image units
    slot_offset: float = 0.45  # where the target starts in the image for left/right slots
    slot_altitudes: tuple[float, float, float] = (1.5, 1.8, 2.1)  # m, left / centre / right
    min_altitude: float = 0.15  # m, lower is a crash
    # the drone's body touching a solid obstacle is a crash; False: only the target and the
    # ground are (the rule before obstacles were solid)
    solid_obstacles: bool = True


@dataclass
class FlightSpec:
    seed: int
    slot: str = "centre"  # "left" | "centre" | "right": where the target starts in the image
    distance: float = 10.0


@dataclass
class FlightResult:
    seed: int
    slot: str
    distance: float
    outcome: str
    time: float  # s at which the outcome was decided
    closest_distance: float  # m
    variant: str | None
    path: list[list[float]] = field(default_factory=list)  # per step [t, x, y, z, yaw]
    commands: list[list[float]] = field(default_factory=list)  # per step [vx, vy, vz, omega_z]
    in_view: list[bool] = field(default_factory=list)
    target: list[float] = field(default_factory=list)  # [3] target centre
    lookalikes_in_view: int = 0  # objects looking like the target in the first frame (lookalike.py)
    hit: str | None = None  # what a crash hit: "target", "ground" or an obstacle's kind
    start_redraws: int = 0  # starts drawn and passed over as blocked before this one
    # a policy flown through the real-time runner (an exported .onnx): the flight's record of
    # it (rate_hz, steps, deadline_misses, latency_median_ms / p99 / max, latencies_ms per step)
    realtime: dict[str, Any] | None = None


def balanced_flights(n: int, seed: int = 0, distance: float = 10.0) -> list[FlightSpec]:
    """n flights cycling left / centre / right; flight i has seed ``seed + i``."""
    return [FlightSpec(seed=seed + i, slot=SLOTS[i % 3], distance=distance) for i in range(n)]


MAX_START_DRAWS = 50  # a flight with no clear start in this many draws is refused


def start_pose(
    spec: SceneSpec, flight: FlightSpec, cfg: ProtocolConfig, hfov_deg: float, draw: int = 0
) -> Start:
    """Start position and yaw so the target (at the origin) appears at the flight's slot.
    ``draw`` > 0: another start of the same flight (its own stream of the flight's seed)."""
    rng = np.random.default_rng([flight.seed, 3] if draw == 0 else [flight.seed, 3, draw])
    d = flight.distance * (1.0 + rng.uniform(-cfg.distance_jitter, cfg.distance_jitter))
    heading = np.deg2rad(sample_range(spec.approach_heading_deg, rng))
    x, y = d * np.cos(heading), d * np.sin(heading)
    k = SLOTS.index(flight.slot)
    z = cfg.slot_altitudes[k] + rng.uniform(-0.1, 0.1)
    offset = (k - 1) * cfg.slot_offset + rng.uniform(-0.08, 0.08)  # -1 left ... +1 right
    bearing = np.arctan2(-y, -x)  # from the drone to the target
    # a target at image offset o (right positive) lies atan(o tan(hfov/2)) clockwise of the
    # optical axis
    yaw = bearing + np.arctan(offset * np.tan(np.deg2rad(hfov_deg) / 2))
    return Start(position=np.array([x, y, z]), yaw=float(yaw))


def clear_start(world: DroneWorld, flight: FlightSpec, cfg: ProtocolConfig) -> tuple[Start, int]:
    """The flight's first start draw that ``world.start_blocker`` finds clear, and how many
    draws before it were blocked."""
    blockers = []
    for draw in range(MAX_START_DRAWS):
        start = start_pose(world.spec, flight, cfg, world.config.camera.hfov_deg, draw)
        blocker = world.start_blocker(flight.seed, start)
        if blocker is None:
            return start, draw
        blockers.append(blocker)
    raise RuntimeError(
        f"no clear start for flight seed {flight.seed} ({flight.slot}, {flight.distance:g} m) "
        f"in {world.spec.name!r} in {MAX_START_DRAWS} draws (blocked: {sorted(set(blockers))})"
    )


class Judge:
    """Scores one flight step by step; :meth:`update` returns an outcome once decided."""

    def __init__(
        self, cfg: ProtocolConfig, target_radius: float = 0.45, distance: float = 10.0
    ) -> None:
        self.cfg = cfg
        self.deadline = cfg.reach_timeout_s * (
            max(1.0, distance / 10.0) if cfg.timeout_scales_with_distance else 1.0
        )
        self.target_radius = target_radius
        self.hold_start: float | None = None
        self.lost_since: float | None = None
        self.closest = np.inf
        self.hit: str | None = None  # what a crash hit

    def update(
        self,
        t: float,
        distance: float,
        in_view: bool,
        offset: Sequence[float],
        altitude: float = 1.0,
        obstacle: str | None = None,
    ) -> str | None:
        """The outcome once decided, else None. ``obstacle``: the kind of solid the drone's
        body touched in this step (None: none; ignored unless ``solid_obstacles``)."""
        cfg = self.cfg
        self.closest = min(self.closest, distance)
        if obstacle is not None and cfg.solid_obstacles:
            self.hit = obstacle
        elif distance < self.target_radius:
            self.hit = "target"
        elif altitude < cfg.min_altitude:
            self.hit = "ground"
        if self.hit is not None:
            return "crash"
        if in_view:
            self.lost_since = None
        else:
            self.lost_since = t if self.lost_since is None else self.lost_since
            if t - self.lost_since > cfg.lost_grace_s - 1e-9:
                return "lost_target"
        centred = (
            in_view
            and abs(offset[0]) <= cfg.centre_tolerance[0]
            and abs(offset[1]) <= cfg.centre_tolerance[1]
        )
        if distance <= cfg.success_radius and centred:
            self.hold_start = t if self.hold_start is None else self.hold_start
            if t - self.hold_start >= cfg.hold_s - 1e-9:
                return "success"
        else:
            self.hold_start = None
        if t >= self.deadline - 1e-9 and self.hold_start is None:
            return "timeout"
        return None


def score_trajectory(
    times: np.ndarray,
    distance: np.ndarray,
    in_view: np.ndarray,
    offset: np.ndarray,
    cfg: ProtocolConfig | None = None,
    altitude: np.ndarray | None = None,
    target_radius: float = 0.45,
    distance_start: float = 10.0,
) -> tuple[str, float]:
    """Outcome and decision time of a recorded trajectory.

    times, distance: [T]; in_view: bool [T]; offset: [T, 2]; altitude: [T] (default: safe).
    A trajectory that ends undecided is scored as a timeout at its last time.
    """
    judge = Judge(cfg or ProtocolConfig(), target_radius, distance_start)
    for i, t in enumerate(times):
        alt = 1.0 if altitude is None else float(altitude[i])
        out = judge.update(float(t), float(distance[i]), bool(in_view[i]), offset[i], alt)
        if out is not None:
            return out, float(t)
    return "timeout", float(times[-1]) if len(times) else 0.0


def fly_one(
    world: DroneWorld,
    policy: Policy,
    flight: FlightSpec,
    cfg: ProtocolConfig,
    keep_frames: bool = False,
) -> tuple[FlightResult, list[np.ndarray]]:
    """Run one flight under the protocol; returns its result (and the frames when asked)."""
    start, redraws = clear_start(world, flight, cfg)
    frame = world.reset(flight.seed, start)
    policy.reset()
    privileged = hasattr(policy, "observe_truth")
    judge = Judge(cfg, world.scene.target_radius[world.target], flight.distance)
    dt = world.nominal_dt
    frames = [frame] if keep_frames else []
    res = FlightResult(
        flight.seed,
        flight.slot,
        flight.distance,
        "timeout",
        0.0,
        np.inf,
        world.scene.variant,
        target=world.target_position().tolist(),
        start_redraws=redraws,
    )
    res.lookalikes_in_view = int(world.in_view(lookalike_centres(world.scene, world.target)).sum())
    max_t = judge.deadline + cfg.hold_s + 1.0
    outcome = None
    while outcome is None and world.time < max_t:
        if privileged:
            policy.observe_truth(truth_of(world))
        cmd = np.asarray(policy.act(frame, dt), dtype=np.float64).reshape(4)
        frame, dt = world.step(cmd)
        view = world.target_view()
        _log_step(res, world, cmd, view.in_view)
        if keep_frames:
            frames.append(frame)
        outcome = judge.update(
            world.time,
            view.distance,
            view.in_view,
            view.offset,
            float(world.state.position[2]),
            world.collided,
        )
    res.outcome = outcome or "timeout"
    res.realtime = realtime_record(policy)
    res.hit = judge.hit
    res.time = round(world.time, 4)
    res.closest_distance = round(float(judge.closest), 4)
    return res, frames


def realtime_record(policy: Policy) -> dict[str, Any] | None:
    """What a policy that runs in a real-time runner recorded of the flight just flown (its
    ``realtime_record()``); None for a policy called directly."""
    record = getattr(policy, "realtime_record", None)
    return record() if record is not None else None


def pooled_realtime(results: list[FlightResult]) -> dict[str, Any] | None:
    """The real-time records of the flights pooled: steps, drops and deadline misses summed,
    the latency quantiles over every step of every flight (None: no flight had a record)."""
    records = [r.realtime for r in results if r.realtime is not None]
    if not records:
        return None
    latencies = np.asarray([v for r in records for v in r["latencies_ms"]], dtype=np.float64)
    counts = ("steps", "frames_received", "frames_dropped", "deadline_misses", "idle_ticks")
    pooled = {"rate_hz": records[0]["rate_hz"], "flights": len(records)}
    pooled.update({k: int(sum(r[k] for r in records)) for k in counts})
    if latencies.size:
        pooled["latency_median_ms"] = float(np.median(latencies))
        pooled["latency_p99_ms"] = float(np.quantile(latencies, 0.99))
        pooled["latency_max_ms"] = float(latencies.max())
    return pooled


def _log_step(res: FlightResult, world: DroneWorld, cmd: np.ndarray, in_view: bool) -> None:
    """The step's pose (t, x, y, z, yaw), command and target visibility, rounded to 4 places."""
    s = world.state
    res.path.append(
        [round(world.time, 4), *(round(float(v), 4) for v in s.position), round(s.yaw, 4)]
    )
    res.commands.append([round(float(v), 4) for v in cmd])
    res.in_view.append(in_view)


# ---------------------------------------------------------------- many flights, many workers


@dataclass(frozen=True)
class Shipped:
    """A policy maker built where the flights run, from copies of the files it loads.

    ``make(copies, *args)`` is the maker, ``copies`` the copies there of ``files`` (checkpoint
    folders, ``.onnx`` files; each copy keeps its name): on the local pool the files
    themselves, on Ray copies sent to each task. The maker is built in a flight's task and
    first called there (a trained policy loads its checkpoint then and keeps it), so later
    flights of the same worker reuse it."""

    make: Callable[..., Callable[[int], Policy]]
    files: tuple[str, ...]
    args: tuple[Any, ...] = ()

    def inputs(self) -> dict[str, Path]:
        """The files, named as :func:`~flymimic.common.executors.map_with_files` ships them."""
        return {name: Path(f) for name, f in zip(self._names(), self.files, strict=True)}

    def build(self, inputs: dict[str, Path]) -> Callable[[int], Policy]:
        return self.make([inputs[name] for name in self._names()], *self.args)

    def _names(self) -> list[str]:
        return [f"policy_{i}/{Path(f).name}" for i, f in enumerate(self.files)]


@dataclass(frozen=True)
class _Fleet:
    """What every flight of one :func:`run_flights` call shares, and the task that flies one
    (``map_with_files``'s ``fn``). ``token`` names the call: a worker keeps the world and the
    policy maker of the last call it flew for (:func:`_fleet_here`), so its next flight of
    the same call builds neither again."""

    token: str
    spec: SceneSpec
    world_cfg: WorldConfig
    factory: Any  # a policy maker, or a Shipped one
    cfg: ProtocolConfig
    video: bool
    threads: int | None  # torch threads of a worker beside others (None: as they are)

    def __call__(self, flight: FlightSpec, folder: Path, inputs: dict[str, Path]) -> dict:
        """Fly ``flight``; its video (if any) is written into ``folder``."""
        world, factory = _fleet_here(self, inputs)
        policy = factory(flight.seed)
        if self.threads is not None and "torch" in sys.modules:
            # one torch thread per worker: with torch's default (one per core) two workers'
            # threads spun against each other, and a flight took ~10x as long
            sys.modules["torch"].set_num_threads(self.threads)
        res, frames = fly_one(world, policy, flight, self.cfg, keep_frames=self.video)
        if self.video:
            from flymimic.drone.eval.video import write_flight_video

            stem = folder / f"flight_{flight.seed:05d}_{flight.distance:g}m"
            write_flight_video(stem, frames, res, world.scene)
        return asdict(res)


_HERE: dict[str, Any] = {}  # this process's fleet: its token, world and policy maker


def _fleet_here(fleet: _Fleet, inputs: dict[str, Path]) -> tuple[DroneWorld, Any]:
    """The world and policy maker of ``fleet`` in this process, built on its first flight."""
    if _HERE.get("token") != fleet.token:
        _close_fleet()
        factory = fleet.factory
        if isinstance(factory, Shipped):
            factory = factory.build(inputs)
        world = DroneWorld(fleet.spec, fleet.world_cfg)
        _HERE.update(token=fleet.token, world=world, factory=factory)
    return _HERE["world"], _HERE["factory"]


def _close_fleet() -> None:
    if "world" in _HERE:
        _HERE.pop("world").close()
    _HERE.clear()


def flight_starts(flights: list[dict[str, Any]]) -> list[tuple[int, str, float]]:
    """(seed, slot, distance) of each flight (as ``asdict`` or summary.json's per_flight has
    them), sorted: two sets of flights with the same starts are the same flights."""
    return sorted(_start(f) for f in flights)


def _start(flight: dict[str, Any]) -> tuple[int, str, float]:
    return (int(flight["seed"]), str(flight["slot"]), float(flight["distance"]))


def flight_file(folder: str | Path, flight: FlightSpec | FlightResult) -> Path:
    """FOLDER/flights/flight_SEED_Dm.json: where one flight's result is kept."""
    return Path(folder) / "flights" / f"flight_{flight.seed:05d}_{flight.distance:g}m.json"


def finished_flights(
    out_dir: str | Path, flights: list[FlightSpec], flown_with: dict[str, Any]
) -> dict[tuple[int, str, float], FlightResult]:
    """The results kept in ``out_dir`` of those of ``flights`` that were flown with
    ``flown_with`` (what :func:`run_flights` stores beside each result: the caller's key and
    the protocol); a file cut off, unreadable or flown otherwise is not one of them."""
    done = {}
    for f in flights:
        try:
            data = json.loads(flight_file(out_dir, f).read_text())
            if data.pop("flown_with", None) != flown_with or _start(data) != _start(asdict(f)):
                continue
            done[_start(asdict(f))] = FlightResult(**data)
        except (OSError, ValueError, TypeError, KeyError):  # none, or not one of ours
            continue
    return done


def _keep_flight(out_dir: Path, result: dict[str, Any], flown_with: dict[str, Any]) -> None:
    atomic_write_json(
        flight_file(out_dir, FlightResult(**result)),
        {**result, "flown_with": flown_with},
        indent=None,
    )


def run_flights(
    scene: str,
    factory: Callable[[int], Policy] | Shipped,
    flights: list[FlightSpec],
    cfg: ProtocolConfig | None = None,
    world_cfg: WorldConfig | None = None,
    workers: int | None = 1,
    video_dir: str | Path | None = None,
    progress: bool = False,
    out_dir: str | Path | None = None,
    key: dict[str, Any] | None = None,
    executor: Kind = "local",
    ray_address: str | None = None,
) -> list[FlightResult]:
    """Fly every flight with a policy made by ``factory(seed)``; the results in the order of
    ``flights``.

    Each flight is one job of an :class:`~flymimic.common.executors.Executor`: ``workers`` at
    once (None: as many as there are CPUs, :func:`~flymimic.common.executors.sized_workers`),
    in this process (one worker), in local worker processes, or as Ray tasks (``executor``
    ray, on the Ray at ``ray_address``) asking for one CPU each. A worker builds the world and
    the policy maker once and flies its next flights with them; beside other workers it runs
    torch on one thread. ``factory`` must pickle unless it runs here (a top-level function or
    class instance); a :class:`Shipped` one is built in the workers from copies of its files,
    so a Ray cluster needs no shared filesystem. The scene is sent parsed. Videos come back
    to ``video_dir``.

    With ``out_dir``, each flight's result is written to ``out_dir/flights/`` (atomically, here)
    the moment it ends, so a run cut off (Ctrl-C, SIGTERM, a crash) keeps every finished flight;
    with ``key`` too (what the policy, scene and renderer are: ``cells.cell_key``), a flight
    already kept there with this key and protocol is read back and not flown again, so a rerun
    into the same ``out_dir`` flies only the rest, on either executor.
    """
    cfg = cfg or ProtocolConfig()
    world_cfg = world_cfg or WorldConfig()
    if video_dir is not None:
        Path(video_dir).mkdir(parents=True, exist_ok=True)
    # as it reads back from JSON (tuples as lists), so a kept flight compares equal
    flown_with = json.loads(json.dumps({"key": key, "protocol": asdict(cfg)}))
    done = {}
    if out_dir is not None:
        out_dir = Path(out_dir)
        (out_dir / "flights").mkdir(parents=True, exist_ok=True)
        done = finished_flights(out_dir, flights, flown_with) if key is not None else {}
    todo = [f for f in flights if _start(asdict(f)) not in done]
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(flights), initial=len(done), desc=f"flying {scene}", unit="flight")

    def keep(index: int, r: dict[str, Any]) -> None:
        if out_dir is not None:
            _keep_flight(out_dir, r, flown_with)
        done[_start(r)] = FlightResult(**r)
        if bar:
            bar.update()

    executor_ = Executor(executor, workers, ray_address)
    apart = executor == "ray" or (executor_.sized() > 1 and len(todo) > 1)
    fleet = _Fleet(
        uuid.uuid4().hex,
        load_scene(scene),
        world_cfg,
        factory,
        cfg,
        video_dir is not None,
        1 if apart else None,
    )
    inputs = factory.inputs() if isinstance(factory, Shipped) else {}
    landing = Path(video_dir) if video_dir is not None else Path(".")  # nothing else lands
    try:
        if todo:
            map_with_files(executor_, fleet, todo, landing, inputs, on_done=keep)
    finally:
        _close_fleet()  # the world this process flew in, if it flew
        if bar:
            bar.close()
    return [done[_start(asdict(f))] for f in flights]


def summarise(results: list[FlightResult], scene: str, policy: str) -> dict[str, Any]:
    """summary.json content: success rate, counts per outcome, per distance, per flight outcomes."""
    n = len(results)
    by_distance: dict[str, dict[str, Any]] = {}
    for d in sorted({r.distance for r in results}):
        rs = [r for r in results if r.distance == d]
        by_distance[f"{d:g}"] = {
            "flights": len(rs),
            "success_rate": sum(r.outcome == "success" for r in rs) / len(rs),
        }
    summary = {
        "environment": scene,
        "policy": policy,
        "flights": n,
        "success_rate": (sum(r.outcome == "success" for r in results) / n) if n else 0.0,
        "outcomes": {o: sum(r.outcome == o for r in results) for o in OUTCOMES},
        # what the crashes hit ("target", "ground", "tree", ...)
        "crashes_by_hit": dict(
            sorted(Counter(r.hit or "unknown" for r in results if r.outcome == "crash").items())
        ),
        "starts_redrawn": sum(r.start_redraws > 0 for r in results),
        "by_distance": by_distance,
        "mean_time_s": float(np.mean([r.time for r in results])) if n else 0.0,
        "per_flight": [
            {
                "seed": r.seed,
                "slot": r.slot,
                "distance": r.distance,
                "outcome": r.outcome,
                "time": r.time,
                "closest_distance": r.closest_distance,
                "variant": r.variant,
                "lookalikes_in_view": r.lookalikes_in_view,
                "hit": r.hit,
                "start_redraws": r.start_redraws,
            }
            for r in results
        ],
    }
    realtime = pooled_realtime(results)
    if realtime is not None:
        summary["realtime"] = realtime
    return summary


def summary_table(summary: dict[str, Any]) -> str:
    """A Markdown table of one summary (one row per start distance)."""
    lines = [
        f"# {summary['policy']} in {summary['environment']}",
        "",
        "| distance (m) | flights | success rate |",
        "|---:|---:|---:|",
    ]
    for d, row in summary["by_distance"].items():
        lines.append(f"| {d} | {row['flights']} | {100 * row['success_rate']:.0f}% |")
    lines += ["", "outcomes: " + ", ".join(f"{k} {v}" for k, v in summary["outcomes"].items())]
    if summary.get("crashes_by_hit"):
        lines.append(
            "crashes: " + ", ".join(f"{k} {v}" for k, v in summary["crashes_by_hit"].items())
        )
    rt = summary.get("realtime")
    if rt and "latency_median_ms" in rt:
        lines.append(
            f"real-time runner at {rt['rate_hz']:g} Hz: {rt['steps']} steps, latency median "
            f"{rt['latency_median_ms']:.1f} ms, p99 {rt['latency_p99_ms']:.1f} ms, "
            f"{rt['deadline_misses']} deadline misses, {rt['frames_dropped']} frames dropped"
        )
    lines.append("")
    return "\n".join(lines)


def _kept(out_dir: Path, result: FlightResult) -> dict[str, Any] | None:
    """The result kept for ``result``'s flight, without what it was flown with (None: none)."""
    try:
        data = json.loads(flight_file(out_dir, result).read_text())
    except (OSError, ValueError):
        return None
    data.pop("flown_with", None)
    return data


def write_results(
    out_dir: str | Path, results: list[FlightResult], summary: dict[str, Any]
) -> Path:
    """DIR/flights/flight_SEED_Dm.json (with the path; those :func:`run_flights` kept there
    stay as they are, with what they were flown with), then DIR/summary.md and
    DIR/summary.json, each written atomically."""
    out = Path(out_dir)
    (out / "flights").mkdir(parents=True, exist_ok=True)
    for r in results:
        if _kept(out, r) != json.loads(json.dumps(asdict(r))):
            atomic_write_json(flight_file(out, r), asdict(r), indent=None)
    atomic_write_text(out / "summary.md", summary_table(summary))
    written = {**summary, "written": time.strftime("%Y-%m-%dT%H:%M:%S")}
    return atomic_write_json(out / "summary.json", written)

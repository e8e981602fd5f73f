"""Push-recovery parameter sweeps: spec files, chunked resumable execution, bisection.

A sweep is described by a :class:`SweepSpec` (TOML or YAML; see ``studies/README.md``)::

    name = "forward"
    robot = "chidori"          # any of robots.available_robots(), or a robot directory's
                               # path (relative: from the spec file's directory)
    plant = "lipm"             # or "mjx" (full body; see below)
    seed = 0                   # for random axes

    [simulation]               # capjax.LipmConfig fields (s); MjxConfig fields for "mjx"
    dt = 0.005
    duration = 5.0

    [gait]                     # capjax.GaitParams fields
    step_time = 1.2

    [params]                   # capjax.ControllerParams overrides (nested tables)
    t_min = 0.5
    [params.stride_limits]
    forward = 0.35

    [push]                     # fixed push settings that no axis overrides
    direction = 0.0            # deg
    duration = 0.1             # s
    support = "right"          # with phase: onset inside a single support
    step = 0

    [axes]                     # one dimension each, in this order
    impulse = {start = 0.0, stop = 60.0, num = 61}     # N s (peak magnitude = impulse/duration)
    phase = {values = [0.25, 0.5, 0.75]}              # fraction of single support
    "stride_limits.forward" = {random = {low = 0.2, high = 0.4}, num = 8}

    [boundary]                 # optional: bisection of the largest recoverable push
    over = "impulse"           # or "magnitude"
    low = 0.0
    high = 80.0
    tol = 0.5                  # N s (N for magnitude)
    [boundary.axes]
    direction = {start = -180.0, stop = 165.0, num = 24}
    strategy_set = {values = ["zmp", "position", "full"]}

Axes are grids (``values`` or ``start/stop/num``, inclusive) or random samples
(``random = {low, high}, num``, uniform, drawn with ``seed``). All random axes share one
``sample`` dimension (Monte-Carlo: ``num`` joint draws, so they must agree on ``num``).

Push axes: ``magnitude`` (the peak force, N), ``impulse`` (N s), ``duration`` (s): two of
the three give the push size (one of magnitude/impulse alone: duration 0.1 s), the third
follows from the profile ``shape`` ("constant", "half_sine", "trapezoid", with ``ramp``,
see :class:`capjax.Push`); ``direction`` (deg, 0 = forward, 90 = left), ``onset`` (s from
the rollout start) or ``phase`` (0-1 inside the single support given by ``support`` =
"right"/"left" and ``step``, the occurrence of that support side, 0 = first), ``height``
(m), ``point`` (full body: one of the robot's named push points, its spec's
``[push_points]``, e.g. "torso", "pelvis"; the LIPM ignores it). ``support``, ``step``,
``shape``, ``ramp`` and ``point`` may be axes too. More pushes in the same rollout:
``[push.2]``, ``[push.3]``, ... with the same keys, their axes ``push.2.magnitude``, ...;
the forces add, and the records counted from the push start at push 1's onset.
With a phase, ``onset = standing_time + k step_time + phase t_ss`` where
``k = 2 step + (support == "left")`` (walking starts on right support).

Parameter axes: any float leaf of :class:`capjax.ControllerParams` by dotted path
(``"t_min"``, ``"stride_limits.forward"``, ``"strategies.angular_momentum"``,
``"am_inertia"`` (both entries) or ``"am_inertia.0"``). ``strategy_set`` takes values
among :data:`STRATEGY_SETS` (cumulative ablation: zmp < position < timing < momentum < full).

Plants: ``"lipm"`` (default) runs :func:`capjax.simulate_batch`; ``robot`` is only a label
there (the parameters are :class:`ControllerParams`' defaults). ``"mjx"`` runs the
full-body closed loop of :mod:`capjax.plants.mjx` on ``robot``'s MJCF model: the
parameters and gait start from the robot's (``MjxPlant.default_params/default_gait``: its
mass, COG height, sole, posture limit, ``t_min = 0.8`` s, foot width) with the spec's
``[params]``/``[gait]`` on top; ``[simulation]`` takes ``duration``, ``standing_time`` and
the other :class:`capjax.plants.mjx.MjxConfig` fields; ``dt``, if given, must equal the
robot's physics step (2 ms); it always runs in float32. Each robot's stabiliser settings
come from its spec's ``[loop]`` table (robots/README.md). ``physics`` picks the physics
backend (:mod:`capjax.physics`): ``"auto"`` (default: :func:`capjax.physics.resolve`,
Warp on one NVIDIA GPU with warp-lang for specs without model/sensing errors or terrain,
else JAX), ``"jax"`` (MJX's JAX implementation, any device, the one gradients need) or
``"warp"`` (MJX's MuJoCo Warp implementation: an NVIDIA GPU and warp-lang,
``pip install 'mujoco-mjx[warp]'``; one device). Warp results agree with JAX's
to float32 noise over a rollout, not bit for bit: a cell replayed with the other backend
(``capjax render`` replays with JAX) can land on the other side of a boundary.

The robot's errors (full body only; :mod:`capjax.perturb`): ``[model]`` sets fields of
:class:`capjax.perturb.ModelError` (the simulated robot against its MJCF: ``mass_scale``,
``torso_mass_scale``, ``torso_com_x/y/z``, ``friction_scale``, ``kp_scale``, ``kv_scale``,
``damping_scale``, ``armature_scale``, ``sole_scale``, ``floor_pitch/roll``; the terrain
step ``step_height``, ``step_margin``, ``step_known``) and ``[sensing]`` those of
:class:`capjax.perturb.SensorNoise` (``com``, ``com_vel``, ``force``, ``zmp`` standard
deviations, ``seed``), in every cell; ``model.<field>`` and ``sensing.<field>`` axes sweep
them (batched: one compiled program for any values)::

    [axes]
    model.mass_scale = {values = [0.8, 1.0, 1.2]}
    model.friction_scale = {start = 0.3, stop = 1.0, num = 8}
    "sensing.com_vel" = {random = {low = 0.0, high = 0.05, method = "sobol"}, num = 64}

A terrain step (``model.step_height`` in ``[model]`` or as an axis, m in [0, 0.2]; 0: none)
is a box under the next footstep after the push onset (:mod:`capjax.perturb` says where and
when); a spec that asks for one runs in a plant whose model carries the box (its own
compiled program: the box's contact slots cost every physics step), any height in it.

The controller's own model error is its ``[params]`` (``mass``, ``com_height``, ``sole``:
what it believes). Delays, in integer control ticks, are ``[sensing] delay`` (the estimate
lags the robot) and ``actuation_delay`` (a servo target acts later), axes like the noise
(``sensing.delay = {values = [0, 2, 5]}``: one compiled program for all, with delay lines
as long as the largest); ``[simulation] sensing_delay`` / ``actuation_delay`` are fixed
delays of the loop, added to them (a program per value).

Random axes may be quasi-random: ``random = {low, high, method = "sobol"}`` (scrambled
Sobol points) or ``"lhs"`` (Latin hypercube), drawn jointly for all the random axes of the
table (which must then share the method) with ``scipy.stats.qmc``, seeded by ``seed``. A
design of one's own is given point by point: ``{samples = [...]}`` on each of its axes
(equal lengths, values may repeat) joins the same ``sample`` dimension; e.g. one error at a
time over many errors in one compiled batch (``studies/robustness.py --gpu``).

Execution (:func:`run_sweep`): the grid is flattened to cells and cut into fixed-size
chunks (a multiple of the device count), every chunk runs the same jitted, sharded batch
(all ControllerParams leaves are batched, so one compilation serves every sweep with the
same :class:`capjax.LipmConfig`, or robot and MjxConfig, and chunk size), and each
finished chunk is written at once to ``<out>/chunks/chunk_NNNNN.npz`` (atomic rename).
Running again with the same out dir and spec resumes where it stopped. Host I/O stays
outside jitted code. An MJX compilation costs about a minute on a 2-core CPU, so keep one
chunk size per study (the CLI runs the bisection on the sweep's executable).

Checks before anything runs: :func:`load_spec` checks every value against its range (a
push that starts after the rollout ends, a ``dt`` longer than the rollout, a direction
outside [-360, 360] deg, ... are errors naming the key), from the axes' bounds (a range or
random axis is never built to be checked; see :meth:`Grid.validate`). :func:`run_sweep`
and :func:`run_boundary` refuse more than :data:`MAX_CELLS` cells (10^7 LIPM, 10^5 MJX)
unless ``max_cells`` (CLI ``--max-cells``) confirms them, with the cell count and the
memory and time they need (:func:`check_size`).

Chunk size: ``--chunk``, else on a CPU 1024 LIPM / 32 MJX cells, and on an accelerator
every cell up to 262,144 LIPM / 16,384 MJX, shrunk until the compiled program takes at
most 75 % of the device memory (:func:`choose_chunk`, which says what it chose).

Devices and hosts: a chunk is sharded over every visible device (``devices`` restricts).
Several hosts run the same command with ``--coordinator host0:port --num-processes N
--process-id i`` (or ``CAPJAX_COORDINATOR``/``CAPJAX_NUM_PROCESSES``/``CAPJAX_PROCESS_ID``;
``--coordinator auto`` on SLURM/Open MPI): :func:`capjax.parallel.initialize_distributed`
joins them with ``jax.distributed``, ``jax.devices()`` spans every host and each chunk is
sharded over all of them (SPMD: every process runs every chunk, each on its own devices).
Process 0 alone reads and writes ``out`` (spec, manifest, chunk files, results, figures)
and broadcasts which chunks are finished, so only its disk needs the directory. Hosts
that come and go: stop the job (a finished chunk is never lost; an unfinished one is run
again) and start it with the new set of hosts, the same spec and ``out``: it resumes from
process 0's chunks at the stored chunk size (padded to a multiple of the new device
count). Results equal the single-device run's outcomes; continuous records agree to float
rounding (in float32 a push on the recoverable boundary can flip; see tests/test_devices.py).

Layout (each module one job; this package re-exports the names other modules use):
``spec`` (the spec format: reading, building, validating, the default studies, TOML out),
``axes`` (axis vocabulary, :class:`Axis`, parsing and range checks), ``grid`` (cells and
their batched inputs), ``mjx_setup`` (the full-body plant of a sweep), ``runner`` (chunk
sizes, the compiled batch, :class:`Runner`), ``size`` (cell limit and estimates),
``outdir`` (out directories: lock, manifest, chunk files), ``run`` (:func:`run_sweep`),
``boundary`` (bisection), ``counterpart`` (the LIPM run with a full-body spec's
resolved parameters: :func:`lipm_region`, the dashed curve on a full-body region.png);
``_checks`` holds the value checks they share. The record
fields are :mod:`capjax.records`'.
"""


from capjax.build import _BUILD_INFO, build_info, study_hash
from capjax.errors import ConfigError
from capjax.records import MJX_RECORD_FIELDS, RECORD_FIELDS, record_fields
from capjax.sweep._checks import _check_keys, _fmt_allowed, _num
from capjax.sweep.axes import (DIRECTION_RANGE, PUSH_AXES, STRATEGY_LABELS, STRATEGY_SETS, Axis,
                               param_paths, param_units, strategies_for)
from capjax.sweep.boundary import find_boundary, run_boundary
from capjax.paths import replace_path as _set_path  # (its old name here)
from capjax.sweep.grid import Grid, _broadcast_params
from capjax.sweep.mjx_setup import MjxSweepConfig, cpu_mjx_max_per_device, mjx_plant, plant_of
from capjax.sweep.outdir import OUT_FORMAT, _atomic_write, _check_writable, _discard, out_dir_lock
from capjax.sweep.run import SweepInterrupted, run_sweep
from capjax.sweep.runner import (ACCEL_CHUNKS, DEFAULT_CHUNK, DEFAULT_CHUNKS, MEMORY_FRACTION,
                                 Runner, _batch_fn, _devices, _precision, choose_chunk,
                                 device_memory, effective_chunk)
from capjax.sweep.counterpart import lipm_counterpart, lipm_region
from capjax.sweep.size import MAX_CELLS, STEP_RATES, check_size, estimate
from capjax.sweep.spec import (DEFAULT_SPECS, MAX_BISECTIONS, BoundarySpec, SweepSpec,
                               _build_spec, _canon, apply_overrides, default_spec,
                               default_spec_text, dumps_toml, edit_spec_text, load_spec,
                               read_params_file, read_spec)

__all__ = [
    "Axis", "BoundarySpec", "DEFAULT_SPECS", "Grid", "MJX_RECORD_FIELDS", "MjxSweepConfig",
    "MAX_CELLS", "PUSH_AXES", "RECORD_FIELDS", "STRATEGY_SETS", "SweepSpec",
    "SweepInterrupted", "apply_overrides", "build_info", "check_size", "default_spec",
    "edit_spec_text", "estimate", "find_boundary", "lipm_counterpart", "lipm_region",
    "load_spec", "out_dir_lock", "param_paths",
    "read_params_file", "record_fields",
    "run_boundary", "run_sweep", "strategies_for", "study_hash",
]

# @package _global_
# Object-goal navigation (paper Sec. 4.5, Algorithm 1 and its appendix): every constant of the
# algorithm, the robot, the simulated world and the engine that renders it. The config group `nav`,
# composed with Hydra by ulrzoo.nav.config.load_nav_config (the keys at the top level, as listed here);
# read by `ulrzoo nav`, `ulrzoo nav evaluate` and data=simworld. Any key can be overridden on the
# commands' lines (e.g. algorithm.max_steps=300); `ulrzoo nav --help` lists them.
engine:                        # the simulator (ulrzoo.nav.engine.Engine), built as _target_(world=, camera=, **other keys)
  _target_: ulrzoo.nav.mujoco_engine.MujocoEngine   # MuJoCo, headless (EGL); any importable class fits
algorithm:
  recovery_frames: 10          # SemanticRecovery: a 360-degree turn, one frame every 36 degrees
  align_step_deg: 10           # ObjectGoalNavigation: rotate in 10-degree steps ...
  align_tolerance: 0.1         # ... until the target's centre is within this fraction of the width of the centreline
  approach_m: 0.20             # then move 20 cm
  stop_fraction: 0.40          # until the target covers >= 40% of the image (also the success criterion)
  confirm_found: true          # "found" only if one more approach step still shows the stop fraction (ours; false: the paper's one frame)
  min_target_pixels: 0.005     # a class "is in S" when it covers at least this fraction of a recovery frame
  waypoint_interval_px: 35     # FloorBasedNavigation: waypoints every N rows of the centreline (at 384)
  branch_px: 35                # a branch: floor deviating from its fitted boundary line by more than 35 px (at 384)
  reference_size: 384          # the output size the pixel constants are given at; scaled to the model's size
  floor_move_m: 0.5            # MoveTo(w): one forward move towards the opening, re-planned on a fresh frame (ours)
  max_floor_moves: 2           # MoveTo(w): floor moves on past the opening reached, re-planned per frame (ours)
  max_waypoint_turn_deg: 60    # a waypoint turning further than this from the heading the robot came in on ends them (ours)
  explore_m: 2.0               # a branch's floor point is placed at most this far (ours)
  map_range_m: 3.5             # the exploration map: floor seen farther than this is not mapped (ours)
  min_opening_m: 0.4           # a frontier of the map shorter than this is no opening (ours)
  max_attempts: 2              # visits to an opening before it is given up (ours)
  max_replans: 3               # a bump on the way: the route is planned again on the map it marked, this often (ours)
  branch_bonus_m: 1.0          # an opening near a branch (the 35 px rule) counts as this much nearer (ours)
  novelty_m: 0.7               # a place this far from every recovery point is new: a full recovery turn there (ours)
  recovery: new_place          # new_place: a recovery turn at each new place; every_move: after every MoveTo (the paper, literally)
  hfov_deg: 90                 # horizontal field of view: pixel offset -> rotation
  max_steps: 300               # the step budget (one step = one rotate or forward command) (ours)
  max_align_rotations: 36      # a full turn's rotations without a move forward give the approach up
  max_bumps: 8                 # bumps during one approach before it is given up ("blocked") (ours)
  stale_bumps: 2               # bumps running without a coverage gain: back off and come from another side (ours)
  reposition_m: 0.6            # how far it backs off, then moves sideways (ours)
  sidestep_deg: 60             # after a bump: turn this far, move sidestep_m, turn back, re-align
  sidestep_m: 0.3
robot:
  radius: 0.2                  # collision circle (m)
  camera_height: 0.8           # m above the floor (a small service robot's head camera)
  camera_pitch_deg: -15        # looking down a little, so that the floor is in view
  fovy_deg: 90
  collision_step_m: 0.02       # forward() advances in steps of this size and stops before any contact
world:
  rooms: [2, 4]                # a corridor with doors into 2-4 rooms
  corridor_width: 1.8
  room_width: [3.6, 4.6]
  room_depth: [3.6, 4.4]
  door_width: 1.1
  wall_height: 2.6
  extra_furniture: [3, 6]      # pieces besides the four targets, per world
noise:                         # actuation noise: what varies between the 5 repeats of a trial (ours; seeded per repeat)
  rotation_deg: 2.0            # sd of each rotation's error (degrees)
  forward_frac: 0.03           # sd of each forward move's error, a fraction of the move
  oracle: false                # false: the oracle's row is the algorithm alone, on exact moves
model:                         # how a trained model runs in the episode (ulrzoo.deploy; the oracle runs none)
  backend: eager               # eager | onnx | torchscript | pt2 (the deploy bench's fastest label-exact here: onnx)
  precision: fp32              # fp32 | bf16 (eager) | int8 (onnx)
render:
  size: null                   # HR render side; null = the model's HR size (64 at quick scale, 384 at paper)
  oracle_size: 64              # the oracle's render side
protocol:
  targets: [sofa, chair, table, painting]
  starts: [corridor, room]
  repeats: 5                   # real repetitions: the same house and starts, the actuation noise drawn anew
  world_seed: 0                # the protocol's house; house h of protocol.houses is world_seed + h
  houses: 1                    # run the 40 trials in this many houses (the committed Table 9: 5)
paths:
  output_dir: ${oc.env:ULRZOO_OUTPUT,outputs}   # where out= defaults to (<output_dir>/nav/...), as paths.output_dir of runs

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
  min_target_pixels: 0.005     # a class "is in S" when it covers at least this fraction of a recovery frame
  waypoint_interval_px: 35     # FloorBasedNavigation: waypoints every N rows of the centreline (at 384)
  branch_px: 35                # a branch: floor deviating from its fitted boundary line by more than 35 px (at 384)
  reference_size: 384          # the output size the pixel constants are given at; scaled to the model's size
  floor_move_m: 0.5            # MoveTo(w): one forward move towards the waypoint, re-planned on a fresh frame
  max_floor_moves: 4           # moves towards the destination between two recoveries
  explore_m: 2.0               # a destination lies at most this far along the floor centreline
  novelty_m: 0.7               # destinations this close to a place already recovered from are not valid
  branch_bonus_m: 1.0          # preference for a frame whose floor shows a branch (an opening)
  hfov_deg: 90                 # horizontal field of view: pixel offset -> rotation
  max_steps: 300               # the step budget (one step = one rotate or forward command)
  max_align_rotations: 36      # a full turn without the target gives the approach up
  max_bumps: 4                 # bumps during one approach before it is given up ("blocked")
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
render:
  size: null                   # HR render side; null = the model's HR size (64 at quick scale, 384 at paper)
  oracle_size: 64              # the oracle's render side
protocol:
  targets: [sofa, chair, table, painting]
  starts: [corridor, room]
  repeats: 5
  world_seed: 0                # the fixed world of the protocol; each repeat perturbs layout and start
paths:
  output_dir: ${oc.env:ULRZOO_OUTPUT,outputs}   # where out= defaults to (<output_dir>/nav/...), as paths.output_dir of runs

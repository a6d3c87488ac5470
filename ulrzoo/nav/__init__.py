"""Object-goal navigation from 16x16 frames (paper Sec. 4.5, Algorithm 1) in a simulated house: the house is plain
data (``world``), simulated by an engine behind one protocol (``engine``; MuJoCo by default, ``mujoco_engine``)."""

"""Object-goal navigation from 16x16 frames (paper Sec. 4.5, Algorithm 1) in a simulated house (MuJoCo)."""

"""Anchor for `physics_step`: a NumPy 3-D double-integrator step (one call = one step), and a
seed-style env step (step, endpoint bounds/speed/4-box checks, eq. 3 reward). Run with the
anchors venv: `.venv-anchors/bin/python crates/double-integrator/benches/numpy_di_step.py`."""
import time, numpy as np
dt = 0.1
p = np.array([5.0, 5.0, 5.0]); v = np.array([0.1, -0.2, 0.3]); a = np.array([1.0, -1.0, 0.5])
def step(p, v, a):
    return p + v*dt + 0.5*a*dt*dt, v + a*dt
n = 200000; t = time.perf_counter()
for i in range(n): q, w = step(p, v, a)
t1 = time.perf_counter() - t
lo = np.zeros(3); hi = np.full(3, 10.0); goal = np.array([9.0, 9.0, 9.0])
boxes = [(np.array([2, 2, 0.]), np.array([4, 4, 6.])), (np.array([6, 2, 4.]), np.array([8, 4, 10.])),
         (np.array([2, 6, 4.]), np.array([4, 8, 10.])), (np.array([6, 6, 0.]), np.array([8, 8, 6.]))]
acts = np.array([[1,0,0],[-1,0,0],[0,1,0],[0,-1,0],[0,0,1],[0,0,-1]], dtype=float)
def env_step(p, v, k):
    p, v = step(p, v, acts[k])
    bad = np.any(p < lo) or np.any(p > hi) or np.any(np.abs(v) > 2.0) or any(np.all(p >= b0) and np.all(p <= b1) for b0, b1 in boxes)
    d = np.linalg.norm(p - goal)
    r = -1000.0 if bad else (1000.0 if d <= 0.5 else -d)
    return p, v, r, np.concatenate([p, v, goal]).astype(np.float32)
m = 50000; pp, vv = p.copy(), np.zeros(3); t = time.perf_counter()
for i in range(m):
    pp, vv, r, obs = env_step(pp, vv, i % 6)
t2 = time.perf_counter() - t
print(f"numpy DI step: {n/t1/1e6:.3f} M steps/s; numpy env step: {m/t2/1e3:.1f} k steps/s")

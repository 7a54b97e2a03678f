"""Issue 48 diagnosis: phase times, redraws and wrist saturation from two trace_netaif.py files (runs/t48/)."""
import numpy as np
from netaif_jax import control_laws
print("phases:", getattr(control_laws, "PHASES", None))
for name in ("80cw", "45cw"):
    try: d = np.load(f'runs/t48/trace_A09_{name}.npz')
    except Exception as e: print(name, e); continue
    err = d['error_deg']; T, B = err.shape
    final = err[-1]; ok = final <= 0.5
    # first iteration after which error stays <= 0.5
    inside = err <= 0.5
    last_out = np.array([np.max(np.nonzero(~inside[:, b])[0]) + 1 if (~inside[:, b]).any() else 0 for b in range(B)])
    ph = d['phase']; cmd = d['command']; res = d['resets']
    wrist_sat = (np.abs(cmd[:, :, 5]) >= 0.999).mean(0)
    print(f"== {name}: converged {ok.mean():.3f}, median iters to converge {np.median(last_out[ok]):.0f}, p90 {np.percentile(last_out[ok], 90):.0f}")
    print("  strength of not converged:", np.round(d['property_motor_strength'][~ok], 2), "shapes", d['shape_id'][~ok])
    # time in each phase (mean over envs)
    for p in np.unique(ph): print(f"  phase {p}: mean iterations {np.mean((ph == p).sum(0)):.0f}")
    print(f"  wrist saturated share of iterations: median {np.median(wrist_sat):.3f}; redraws total median {np.median(res.sum(0) if res.ndim==2 else res):.0f}")
    # redraws by phase
    r = res if res.ndim == 2 else None
    if r is not None:
        for p in np.unique(ph): print(f"  redraws in phase {p}: mean {np.mean(np.where(ph == p, r, 0).sum(0)):.0f}")
    # error vs time checkpoints
    for t in (500, 1000, 1500, 2000, 2500, 2999): print(f"  t={t}: median err {np.median(err[t]):.2f}, share inside {np.mean(err[t] <= 0.5):.2f}")

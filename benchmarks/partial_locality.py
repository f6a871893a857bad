"""The three variants of partial_update on four skills: the change of the reproduction outside
the corrected range (mm) and the correction learned inside (docs/decisions.md, README).

Run: PYTHONPATH=src python benchmarks/partial_locality.py
"""
import numpy as np, liveteach as lt
from pathlib import Path
from liveteach.models.datasets import kinesthetic_demos
from liveteach.numerics.phase import DiscretePhase
V = ("seed", "keep", "local")
def report(name, model, batch, g, masks, inside, col):
    before = model.predict(g)
    for v in V:
        new = lt.partial_update(model, batch, alpha=10.0, input_marginal=v)
        d = np.linalg.norm(new.predict(g) - before, axis=1) * 1e3
        ins = (new.predict(inside)[:, col] - model.predict(inside)[:, col]).mean() * 1e3
        print(f"{name:10s} {v:6s} " + " ".join(f"{k}: max {d[m].max():7.3f} rms {np.sqrt(np.mean(d[m]**2)):7.3f}" for k, m in masks.items()) + f" | inside {ins:6.2f} mm")
t = np.arange(0, 10, 1e-3)
X = np.c_[lt.RhythmicPhase(period=10.0)(t), 0.03 - 0.04 * np.exp(-0.5 * ((t % 2.5 - 1.25) / 0.35) ** 4)]
model = lt.GMM(15, periodic={0: 2*np.pi}).fit(X)
s = np.random.default_rng(0).uniform(0.3, 1.3, 3000); batch = np.c_[s, np.full_like(s, 0.03)]
g = np.linspace(0, 2*np.pi, 2000, endpoint=False)
report("tour", model, batch, g, {"out": (g < 0.3) | (g > 1.3), "beyond0.3": (g < 0.0) | (g > 1.6)}, np.linspace(0.5, 1.1, 50), 0)
at = np.array([1.86])
for v in V:
    new = lt.partial_update(model, batch, input_marginal=v); print(v, "at 1.86:", abs(new.predict(at)[0,0]-model.predict(at)[0,0])*1e3)
D = Path(__file__).resolve().parents[1] / "tests" / "data"
model = lt.GMM.load(D / "keep_unreached_model.npz"); batch = np.load(D / "keep_unreached_batch.npy")
g = np.linspace(0, 1, 1001)
report("handwrit", model, batch, g, {"b0.05": (g < 0.28) | (g > 0.72), "b0.1": (g < 0.23) | (g > 0.77)}, np.linspace(0.4, 0.6, 50), 1)
demos = kinesthetic_demos(5, seed=0)
Xd = np.vstack([np.c_[DiscretePhase(d[-1, 0])(d[:, 0]), d[:, 1:]] for d in demos])
model = lt.GMM(8, random_state=0).fit(Xd)
s = np.random.default_rng(0).uniform(0.10, 0.25, 3000); batch = np.c_[s, model.predict(s) + [0.0, 0.0, 0.01]]
g = np.linspace(Xd[:, 0].min(), 1.0, 1000)
report("discrete", model, batch, g, {"out": (g < 0.10) | (g > 0.25), "b0.05": (g < 0.05) | (g > 0.30)}, np.linspace(0.13, 0.22, 50), 2)
Xt = np.vstack([np.c_[d[:, 0] / d[-1, 0], d[:, 1:]] for d in demos])
model = lt.GMM(12, random_state=0).fit(Xt)
s = np.random.default_rng(1).uniform(0.35, 0.65, 3000); batch = np.c_[s, model.predict(s) + [0.0, 0.0, 0.01]]
g = np.linspace(0, 1, 1000)
report("time12", model, batch, g, {"out": (g < 0.35) | (g > 0.65), "b0.08": (g < 0.27) | (g > 0.73)}, np.linspace(0.4, 0.6, 50), 2)

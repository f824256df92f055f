"""calibrate.sensitivity against finite differences of the model in float64."""

import numpy as np

import micromech as mm
from calibrate.model import TestSpec
from calibrate.sensitivity import evaluate_batch, sensitivity_map
from micromech import scenes

NAMES = ["k_p0", "xi", "fad0_n"]
QUANTITIES = ["q_kPa", "eps_vol_pct", "G_MPa"]


def test_sensitivities_are_derivatives_per_unit_log_of_the_model():
    """d y / d log(theta) along the path (the map's jacobians, path_sensitivity's too)
    against central differences in log(theta) of evaluate_batch (2 P parameter sets in
    one run); the map is the RMS of each over the path divided by max |y|."""
    scene = scenes.drained_triaxial(100.0, 2.0, steps=12)
    grout = mm.material("fontainebleau", "intra-j-0.175")
    e0 = 0.55
    smap = sensitivity_map([TestSpec("t", scene, e0)], grout, NAMES, QUANTITIES)
    assert smap["status"].tolist() == [0] and smap["names"] == NAMES
    theta = np.array([mm.to_public(grout)[n] for n in NAMES])
    h = 1e-6
    steps = np.exp(h * np.eye(len(NAMES)))
    runs = evaluate_batch(
        scene, grout, e0, NAMES, np.concatenate([theta * steps, theta / steps]), QUANTITIES
    )
    assert np.all(runs["status"] == 0)
    path = smap["paths"][0]
    for k, q in enumerate(QUANTITIES):
        fd = (runs[q][: len(NAMES)] - runs[q][len(NAMES) :]).T / (2 * h)
        J = smap["jacobians"][0][q]
        assert J.shape == (scene.steps + 1, len(NAMES))
        for j, n in enumerate(NAMES):
            err = np.linalg.norm(fd[:, j] - J[:, j]) / np.linalg.norm(J[:, j])
            assert err < 1e-6, (q, n, err)
        rms = np.sqrt(np.mean(J**2, axis=0)) / np.max(np.abs(path[q]))
        np.testing.assert_allclose(smap["by_quantity"][0, k], rms, rtol=1e-12)
    np.testing.assert_allclose(
        smap["map"][0], np.sqrt(np.mean(smap["by_quantity"][0] ** 2, axis=0)), rtol=1e-12
    )

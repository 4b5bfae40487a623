"""The shipped learned models, as data: one directory per model (model.zip, manifest.json, training_curve.png).

Installed as the package ``puma_models``, so ``puma-bench compare`` finds them without a checkout
(:func:`baselines.bench.compare.shipped_models`).
"""

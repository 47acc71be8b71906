"""The autonomy stack shared by every world: estimator, observation, action mapping,
safety gate. No simulator, MuJoCo or torch import here: typed measurements in,
commands out, batched over a leading axis."""

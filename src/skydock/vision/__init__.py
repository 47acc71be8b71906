"""The simulated camera (simulation side): child-camera frames of the deck rendered from true poses.

:mod:`skydock.vision.render` draws the planar deck by its exact camera homography (the fast
path used in campaigns); :mod:`skydock.vision.render_mujoco` renders the MuJoCo scene (the
reference); :mod:`skydock.vision.in_loop` reads the frames with the real detector of
:mod:`skydock.autonomy.vision` inside the recovery loop.
"""

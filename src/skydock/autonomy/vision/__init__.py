"""Vision on the child: camera model, the deck's fiducial, detection and pose (runs on rendered and real frames).

Nothing here imports a simulator, MuJoCo or torch: the same code reads frames rendered by
:mod:`skydock.vision` and frames from a real camera.
"""

"""Data: image IO, the training-batch pipeline (stream, augmentation, sources, prefetch),
KITTI's formats (``kitti``), the synthetic driving world (``synthetic``) and an analytic
test scene (``analytic``)."""

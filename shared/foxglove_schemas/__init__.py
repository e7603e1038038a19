"""Foxglove's official JSON schemas (FrameTransform, SceneUpdate, Log), as published in
the npm package ``@foxglove/schemas`` 2.1.0 (MIT licence: see NOTICE)."""

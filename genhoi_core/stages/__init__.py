"""The three stages of the GenHOI pipeline, one module each.

* stage 1, :mod:`~genhoi_core.stages.keyframes`: Object-AnchorNet places the
  object at K keyframes of the human motion (the paper's 3D HOI keyframe
  recovery);
* stage 2, :mod:`~genhoi_core.stages.densify`: ContactDM fills in the dense
  window from those keyframes (diffusion sampling, keyframe binding,
  reconstruction guidance);
* stage 3, :mod:`~genhoi_core.stages.finishing` and
  :mod:`~genhoi_core.stages.verify`: the contact-consistent finishing stage
  turns each candidate into one rigid-body story, and the MuJoCo verifier picks
  the best of N candidates.

:class:`genhoi_core.pipeline.GenHOIPipeline` chains them.
"""

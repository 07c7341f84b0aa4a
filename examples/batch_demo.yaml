# genhoi batch examples/batch_demo.yaml --out out/batch_demo
# 4 objects x 3 prompts x 2 seeds = 24 items. Paths are relative to this file.
# chair.obj and stool.obj are procedural_object("chair"/"stool", 0) of genhoi_core.data.objects.
objects:
  - ../genhoi_core/assets/objects/box.obj
  - ../genhoi_core/assets/objects/bucket.obj
  - objects/chair.obj
  - objects/stool.obj
prompts:
  - "lift the {noun} and put it down"
  - "push the {noun} forward"
  - "pick up the {noun} and carry it"
count: 2
options:
  frames: 120
  sampler: ddim
  steps: 50
  candidates: 1

"""Torch networks, their training, and the small weight files shipped in models/weights/.

`models.vgg.VGG16Features` (VGG16's conv stack in torchvision's layout), `models.features`
(`FeatureExtractor`, `load_default`, `load_checkpoint`), `models.train_features` (training on
views rendered by `sim.training_views`; `tnr train features` makes the shipped weights),
`models.training_views` (the containers those views arrive in), `models.feature_eval`
(held-out recall@1, stage-II offset error, speed), `models.deepvo` and `models.place_classifier`
(the DSL diagnoser's networks). models/ takes arrays: it never imports sim/, scenes/ or MuJoCo.
Submodules are imported on use, so `import models` stays cheap.
"""

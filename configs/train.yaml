# maif train: the defaults live in maif.trainers.config.TrainConfig (one comment per field);
# experiment=NAME picks a preset from experiment/ that overrides them.
defaults:
  - train_schema
  - _self_
  - experiment: default

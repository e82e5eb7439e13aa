# Smoke stand-in of 4Seasons Neighborhood: the synth_loop town, the other training and test
# traversal than synth_loop_a.
_target_: robustloc.data.datamodule.PoseDataModule
root: ${data_root}
scene: synth_loop
train_sequences: [train_b]
test_sequences: [test_b]

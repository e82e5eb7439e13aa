# Smoke stand-in of 4Seasons Business Campus: the synth_loop town, one training and one test
# traversal (so that it is not the same experiment as any other table cell).
_target_: robustloc.data.datamodule.PoseDataModule
root: ${data_root}
scene: synth_loop
train_sequences: [train_a]
test_sequences: [test_a]

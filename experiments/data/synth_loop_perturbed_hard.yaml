# CPU-scale stand-in of Perturbed RobotCar Hard: synth_loop's test traversals corrupted with
# robustloc-prepare perturb --scene synth_loop --preset hard (training traversals linked clean).
_target_: robustloc.data.datamodule.PoseDataModule
root: ${data_root}
scene: synth_loop_perturbed_hard
train_sequences: [train_a, train_b]
test_sequences: [test_a, test_b]

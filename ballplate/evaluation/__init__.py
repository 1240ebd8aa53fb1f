"""Evaluation: controllers judged on the simulated rig, and recorded runs replayed.

The simulated closed loop (:mod:`~ballplate.evaluation.simulate`), the control
benchmark's scenarios (:mod:`~ballplate.evaluation.scenarios`) and held-out
protocol (:mod:`~ballplate.evaluation.held_out`), the whole benchmark of a rig
(:mod:`~ballplate.evaluation.benchmark`), the tuner's search
(:mod:`~ballplate.evaluation.tuning`) and its table (:mod:`~ballplate.evaluation.tuning_table`), the batch
replay of a dataset (:mod:`~ballplate.evaluation.replay`), a sim-rig run judged on its simulated ball
(:mod:`~ballplate.evaluation.sim_rig_truth`) and the executor every sweep runs its
runs through (:mod:`~ballplate.evaluation.executor`). It sits between the pipeline it drives and
the jobs of ``app/`` that wrap it, so that a library user can call any of it.
"""

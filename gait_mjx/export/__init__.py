"""Taking a trained controller to the robot: the control law as one ONNX graph, a distilled smaller actor, and
their real-time cost (``docs/export.md``).

* ``controller`` - the law of one physics step as a pure JAX function of sensor values (what is exported);
* ``onnx_export`` - ``gait-mjx export``: the law of a run as ONNX (jax2onnx), checked under onnxruntime first;
* ``closed_loop`` - a controller driving the MuJoCo C walker, and the evaluation's metrics of that record;
* ``distill`` - ``gait-mjx distill``: a smaller actor regressed on the teacher's actions (plus DAgger states).
"""

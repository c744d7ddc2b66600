"""RTMCT trajectory prediction: pre-processing, model, baselines, metric kernels, datasets and the ``Predictor`` API.

``Predictor.from_file("weights/rtmct/sim.pt").predict(histories, labels, robot_history=...)`` -> ``Predictions``.
"""

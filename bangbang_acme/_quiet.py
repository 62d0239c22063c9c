"""Defaults that keep the terminal free of noise that is not ours to fix.

Set before TensorFlow or dm_control is imported; a value the user set is always kept.
"""
import os

# TensorFlow's C++ INFO/WARNING lines (oneDNN notices, CPU feature banners).
os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")
# dm_control imports a renderer at import time; on a headless machine GLFW warns about DISPLAY.
# EGL is headless and what the GPU machines support; we never render during training.
if "DISPLAY" not in os.environ:
    os.environ.setdefault("MUJOCO_GL", "egl")
# Several JAX processes (learner, actors) share one machine: take memory as needed.
os.environ.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")
# The actors' numpy forward pass multiplies one vector at a time: threaded OpenBLAS only adds
# spinning threads that fight the environment and the learner for cores (bench/actor.py measured
# the numpy actor ~5x slower with it on a busy 2-core machine). Read when numpy is first imported.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

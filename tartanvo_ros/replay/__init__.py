"""Bag-replay harness: replay recordings through the node's pipeline (offline or live), score, report.

Arrows point one way: replay -> pipeline/network, replay -> msg_adapters, replay -> evaluation.
"""

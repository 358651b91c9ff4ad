"""Ground-truth human sequences: rigged bodies posed by motion data, sampled like a capture.

Encoder/tool side only (uses scipy, pygltflib, PIL); nothing on the decoding path imports it.
Entry point: :func:`pccodec.synth.sequence.make_sequence`.
"""

"""The network's inference calls through TorchScript traces: the same ops without Python's per-op cost.

At batch 1 the AnchDrive pass is about 1,500 small tensor ops, and most of its time is the Python
dispatch around them, not the arithmetic. A trace (`torch.jit.trace`) records the ops of one call
and replays them from C++: the outputs are bit-identical to the eager call on this network (tested),
at roughly half the CPU time. A trace fixes the shapes and the Python-side constants it saw (batch
size, number of extra candidates, denoising steps, start timestep), so one trace is kept per such
signature, and the least recently used one is dropped beyond `max_traces`. A signature is traced on
its second call: a one-off call (a test, a demo's single plan) runs eager rather than pay the trace.

Traced calls run under `torch.inference_mode` like the eager ones; training never uses them.
torch marks `torch.jit.trace` deprecated (in favour of `torch.compile` and `torch.export`), but on this
network neither of those is faster than eager at batch 1 (an exported graph measured 12–20 ms against
10–20 ms eager and 6–12 ms traced, CPU time, interleaved; `torch.compile` took a minute to compile and
was not faster, docs/RESULTS.md). Where a torch release drops it, the policy falls back to the eager
network and the planner says so (`model_trace_failed`).
"""

from __future__ import annotations

import dataclasses
import warnings
from collections import OrderedDict
from typing import Any, Callable

import torch
from torch import nn

from hybridplan.model.network import AnchDriveNet, Context, SampleOutput


class TracedNet:
    """`sample` and `subscore_logits` of an `AnchDriveNet` through traces keyed by their signature."""

    def __init__(self, net: AnchDriveNet, max_traces: int = 8):
        self.net = net
        self.max_traces = max_traces
        self._traces: OrderedDict[tuple, tuple[torch.jit.ScriptModule, Any]] = OrderedDict()
        self._seen: OrderedDict[tuple, None] = OrderedDict()

    def sample(self, batch: dict[str, torch.Tensor], steps: int, noise_n: torch.Tensor, inference_t: int,
               extra_xy: torch.Tensor | None = None) -> SampleOutput:
        """`AnchDriveNet.sample` with the same arguments (the noise draw is required)."""
        keys = tuple(sorted(batch))
        inputs = (noise_n, *([] if extra_xy is None else [extra_xy]), *(batch[k] for k in keys))
        net = self.net

        def call(noise, *rest):
            extra, vals = (None, rest) if extra_xy is None else (rest[0], rest[1:])
            return net.sample(dict(zip(keys, vals)), steps, noise, inference_t, extra)

        return self._run(("sample", steps, inference_t, extra_xy is None, keys), call, inputs)

    def subscore_logits(self, ctx: Context, cand_xy: torch.Tensor) -> torch.Tensor:
        """`AnchDriveNet.subscore_logits` of candidate points (B, C, 8, 2) on an encoded context."""
        tensors, spec = _flatten(ctx)
        net = self.net

        def call(xy, *flat):
            return net.subscore_logits(_unflatten(spec, list(flat)), xy)

        return self._run(("subscores", spec), call, (cand_xy, *tensors))

    def clear(self) -> None:
        """Drop every trace (they share the network's weights, but not a changed structure or config)."""
        self._traces.clear()
        self._seen.clear()

    def _run(self, key: tuple, call: Callable, inputs: tuple):
        key = key + tuple((tuple(x.shape), x.dtype, x.device) for x in inputs)
        if key not in self._traces:
            if key not in self._seen:  # first call of this signature: eager
                self._seen[key] = None
                while len(self._seen) > 4 * self.max_traces:
                    self._seen.popitem(last=False)
                return call(*inputs)
            self._traces[key] = self._trace(self.net, call, inputs)
            while len(self._traces) > self.max_traces:
                self._traces.popitem(last=False)
        self._traces.move_to_end(key)
        module, spec = self._traces[key]
        return _unflatten(spec, list(module(*inputs)))

    @staticmethod
    def _trace(net: nn.Module, call: Callable, inputs: tuple):
        """Trace `call` on `inputs`; its output (tensors inside dataclasses, None allowed) comes back flat.
        The network is a submodule of the traced one, so the trace reads its parameters, not copies."""
        spec_box = []

        class Flat(nn.Module):
            def __init__(self):
                super().__init__()
                self.net = net

            def forward(self, *args):
                tensors, spec = _flatten(call(*args))
                spec_box.append(spec)
                return tuple(tensors)

        with warnings.catch_warnings():
            # the warnings name shape-derived constants (batch size, mode count, timesteps): part of the key
            warnings.simplefilter("ignore", torch.jit.TracerWarning)
            warnings.filterwarnings("ignore", "`torch.jit.trace", DeprecationWarning)
            module = torch.jit.trace(Flat(), inputs, check_trace=False)
        return module, spec_box[0]


def _flatten(obj) -> tuple[list[torch.Tensor], Any]:
    """Tensors of `obj` (a tensor, None, or a dataclass of those, nested) in order, and its structure."""
    if obj is None:
        return [], None
    if isinstance(obj, torch.Tensor):
        return [obj], "tensor"
    if dataclasses.is_dataclass(obj):
        tensors, fields = [], []
        for f in dataclasses.fields(obj):
            sub, spec = _flatten(getattr(obj, f.name))
            tensors += sub
            fields.append((f.name, spec))
        return tensors, (type(obj), tuple(fields))
    raise TypeError(f"cannot trace an output of type {type(obj).__name__}")


def _unflatten(spec, tensors: list[torch.Tensor]):
    """The inverse of `_flatten`: consumes `tensors` from the front."""
    if spec is None:
        return None
    if spec == "tensor":
        return tensors.pop(0)
    cls, fields = spec
    return cls(**{name: _unflatten(sub, tensors) for name, sub in fields})

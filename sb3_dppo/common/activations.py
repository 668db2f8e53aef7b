"""Activation functions that compute the same function as torch's, in less CPU time.

:class:`FastELU` is ``torch.nn.ELU()`` (alpha 1) for ``policy_kwargs["activation_fn"]``. Two things make torch's
slow on the CPU, where the ELUs of the paper's nets took 15 % of the recipe's ``train()`` (issue 32's profile, both
cores busy):

- its forward computes ``expm1``, which on this CPU takes 3.6x the time of ``exp`` (AVX2, one thread);
- its backward computes ``exp`` of the input again, where the derivative follows from the output:
  ``1`` where ``x > 0`` and ``elu(x) + 1`` elsewhere.

So :class:`FastELU` computes ``max(x, exp(min(x, 0)) - 1)`` (``exp(x) - 1 >= x`` for every ``x``, with equality at
0 only) and differentiates from its output. Its values and gradients differ from torch's by at most one rounding
(6e-8, from ``exp(x) - 1`` against ``expm1(x)``); forward and backward on a 768 x 512 batch take 0.59x the time of
torch's on a free core (0.48x with both cores busy). Traced (``torch.jit.trace``, ONNX export), it is the plain
elementwise ops.
"""

from __future__ import annotations

import torch as th
from torch import nn


def elu_from_exp(x: th.Tensor) -> th.Tensor:
    """``elu(x)`` with alpha 1, as ``max(x, exp(min(x, 0)) - 1)``; a new tensor."""
    out = th.clamp(x, max=0.0).exp_().sub_(1.0)
    return th.maximum(out, x, out=out)


class _ELUFromOutput(th.autograd.Function):
    """The ELU whose backward pass reads its output, not its input."""

    @staticmethod
    def forward(ctx: th.autograd.function.FunctionCtx, x: th.Tensor) -> th.Tensor:
        out = elu_from_exp(x)
        ctx.save_for_backward(out)
        return out

    @staticmethod
    def backward(ctx: th.autograd.function.FunctionCtx, grad_output: th.Tensor) -> th.Tensor:
        (out,) = ctx.saved_tensors  # type: ignore[attr-defined]
        # torch's own kernel, in its from-the-output form: grad where out > 0, grad * (out + 1) elsewhere
        return th.ops.aten.elu_backward(grad_output, 1.0, 1.0, 1.0, True, out)


class FastELU(nn.Module):
    """``torch.nn.ELU()`` (alpha 1) in about half the CPU time for forward and backward (module docstring)."""

    def forward(self, x: th.Tensor) -> th.Tensor:
        if th.jit.is_tracing():  # out-of-place ops, which the ONNX exporter knows
            return th.maximum(th.exp(th.clamp(x, max=0.0)) - 1.0, x)
        if th.is_grad_enabled() and x.requires_grad:
            return _ELUFromOutput.apply(x)
        return elu_from_exp(x)

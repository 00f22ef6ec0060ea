"""A single-hidden-layer feed-forward (BP) network as pure numpy functions (thesis sec. 4.3).

y = W2 tanh(W1 x_s + b1) + b2 for inputs x (N, n_in), outputs y (N, n_out); the inputs are scaled
x_s = x / x_scale by fixed per-input factors taken from the training data (part of the network,
never trained). The weights travel as one flat vector w = [W1, b1, W2, b2] (row-major), the
thesis's W_k of Eq. 81; :func:`output_jacobian` is J_Y of Eq. 87 for every sample.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class NetworkShape:
    """Sizes of the network: inputs, hidden neurons (tanh), outputs (linear)."""

    n_in: int
    n_hidden: int
    n_out: int

    @property
    def n_weights(self) -> int:
        return self.n_hidden * (self.n_in + 1) + self.n_out * (self.n_hidden + 1)


@dataclass(frozen=True)
class Network:
    """A trained or initial network: its shape, the flat weights and the input scale factors."""

    shape: NetworkShape
    weights: np.ndarray
    x_scale: np.ndarray

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Outputs (N, n_out) for inputs (N, n_in)."""
        return forward(self.shape, self.weights, np.atleast_2d(x) / self.x_scale)


def unpack(shape: NetworkShape, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(W1 (h, n_in), b1 (h,), W2 (n_out, h), b2 (n_out,)) views of the flat weight vector."""
    h, ni, no = shape.n_hidden, shape.n_in, shape.n_out
    k1 = h * ni
    k2 = k1 + h
    k3 = k2 + no * h
    return w[:k1].reshape(h, ni), w[k1:k2], w[k2:k3].reshape(no, h), w[k3:k3 + no]


def initial_weights(shape: NetworkShape, seed: int) -> np.ndarray:
    """Seeded initial weights: hidden weights N(0, 1/n_in) and biases N(0, 1) (inputs scaled to
    about [-1, 1], so each neuron's tanh starts in its active range), output weights N(0, 1/h),
    output bias 0."""
    rng = np.random.default_rng(seed)
    h, ni, no = shape.n_hidden, shape.n_in, shape.n_out
    return np.concatenate([rng.normal(0.0, 1.0 / np.sqrt(ni), h * ni), rng.normal(0.0, 1.0, h),
                           rng.normal(0.0, 1.0 / np.sqrt(h), no * h), np.zeros(no)])


def forward(shape: NetworkShape, w: np.ndarray, xs: np.ndarray) -> np.ndarray:
    """Outputs (N, n_out) of the network for scaled inputs xs (N, n_in)."""
    W1, b1, W2, b2 = unpack(shape, w)
    return np.tanh(xs @ W1.T + b1) @ W2.T + b2


def output_jacobian(shape: NetworkShape, w: np.ndarray, xs: np.ndarray) -> np.ndarray:
    """dy/dw (N, n_out, n_weights) at scaled inputs xs (N, n_in): thesis Eq. 87 per sample, by
    back-propagation through tanh (d tanh = 1 - tanh^2)."""
    W1, b1, W2, _ = unpack(shape, w)
    n = xs.shape[0]
    h, ni, no = shape.n_hidden, shape.n_in, shape.n_out
    a = np.tanh(xs @ W1.T + b1)  # (N, h)
    g = W2[None, :, :] * (1.0 - a**2)[:, None, :]  # dy_o / d(pre-activation_j): (N, no, h)
    J = np.empty((n, no, shape.n_weights))
    J[:, :, :h * ni] = (g[:, :, :, None] * xs[:, None, None, :]).reshape(n, no, h * ni)
    J[:, :, h * ni:h * ni + h] = g
    k = h * ni + h
    J[:, :, k:k + no * h] = 0.0
    for o in range(no):
        J[:, o, k + o * h:k + (o + 1) * h] = a
    J[:, :, k + no * h:] = np.eye(no)[None]
    return J


def input_jacobian(net: Network, x: np.ndarray) -> np.ndarray:
    """dy/dx (N, n_out, n_in) of a network at raw inputs x (N, n_in)."""
    W1, b1, W2, _ = unpack(net.shape, net.weights)
    xs = np.atleast_2d(x) / net.x_scale
    a = np.tanh(xs @ W1.T + b1)
    return np.einsum("oh,nh,hi->noi", W2, 1.0 - a**2, W1) / net.x_scale

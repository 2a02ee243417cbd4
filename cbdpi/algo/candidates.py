"""The two many-candidate maxima of an update, and how they are computed fast.

    greedy step (3.3)   best of 200 uniform actions per state under min(Q^A, Q^B) (or Q^A)
    V(s') (Eq. 4)       best of 50 decoded actions per next state under min(Q^A, Q^B)

Both evaluate a Q-network on ``[Nc, N, K]`` (critic, state, candidate) triples: 16 x 512 x 200
for the greedy step of the paper's configuration. ``CandidateEvaluator`` runs them either
compiled, in the candidate-major element-wise form inductor fuses into one loop per evaluation
(``stacked.candidate_outputs``: the ``[Nc, N, K, hidden]`` activations are never materialised), or
eagerly, in cache-sized chunks of the matmul form (``compile=false``, or networks deeper than one
hidden layer). Both give the same values and indices (tests/test_reference.py).
"""

from __future__ import annotations

import torch

from cbdpi.algo.critics import StackedQNetwork
from cbdpi.algo.vae import ConditionalVAE

# Eager evaluation of many candidates per state is done in chunks of about this many hidden
# activations, so that a chunk stays in cache instead of streaming gigabytes through memory.
EAGER_CHUNK_ELEMENTS = 1 << 23

# Inductor stops fusing a pointwise chain once it reads more than 12 inputs and materialises the
# [Nc, N, K, H] activations instead; the VAE decoder's 8 latent inputs cross that line (many
# times slower: docs/performance.md). Raising the thresholds keeps each evaluation one fused loop.
COMPILE_OPTIONS = {
    "realize_reads_threshold": 64,
    "realize_opcount_threshold": 256,
    "realize_cpu_opcount_threshold": 256,
    "realize_acc_reads_threshold": 64,
    "realize_cpu_acc_reads_threshold": 64,
}


# ---------------------------------------------------------------------------- matmul form (eager)
def _q_candidates(q_a: StackedQNetwork, q_b: StackedQNetwork | None, obs, actions) -> torch.Tensor:
    """Q^A(s, a) or min(Q^A, Q^B)(s, a) for ``actions: [Nc, N, K, A]``; state parts once per state."""
    q = q_a(obs, actions)
    return q if q_b is None else torch.minimum(q, q_b(obs, actions))


def _best_candidate_and_min(q_a, q_b, obs, actions) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    q = _q_candidates(q_a, q_b, obs, actions)
    value, index = q.max(-1)
    return value, index, q.amin(-1)


def _decode(vae: ConditionalVAE, obs: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
    """Decoder actions for ``z: [Nc, N, K, latent]`` at ``obs: [Nc, N, O]`` -> ``[Nc, N, K, A]``."""
    nc, n, k, _ = z.shape
    return vae.decode(obs.reshape(nc * n, -1), z.reshape(nc * n, k, -1)).view(nc, n, k, -1)


def _best_decoded(q_a, q_b, vae: ConditionalVAE, obs, z) -> tuple[torch.Tensor, torch.Tensor]:
    return _q_candidates(q_a, q_b, obs, _decode(vae, obs, z)).max(-1)


# ---------------------------------------------------------- candidate-major form (torch.compile)
def _fused_q_candidates(q_a, q_b, obs, actions_t) -> torch.Tensor:
    q = q_a.candidates(obs, actions_t)
    return q if q_b is None else torch.minimum(q, q_b.candidates(obs, actions_t))


def _fused_best_candidate_and_min(q_a, q_b, obs, actions):
    q = _fused_q_candidates(q_a, q_b, obs, actions.transpose(-1, -2))
    value, index = q.max(-1)
    return value, index, q.amin(-1)


def _fused_decode(vae: ConditionalVAE, obs, z):
    nc, n, k, latent = z.shape
    z_t = z.reshape(nc * n, k, latent).transpose(-1, -2)
    return vae.decode_candidates(obs.reshape(nc * n, -1), z_t).view(nc, n, -1, k)


def _fused_best_of(q_a, q_b, obs, actions_t):
    return _fused_q_candidates(q_a, q_b, obs, actions_t).max(-1)


class CandidateEvaluator:
    """``best_and_min`` (greedy step) and ``best_decoded`` (V(s')), compiled or chunked.

    ``fused``: compile the candidate-major forms (one-hidden-layer networks only); otherwise the
    eager matmul form walks the candidates in chunks of ``EAGER_CHUNK_ELEMENTS`` hidden units.
    Candidates arrive as ``[Nc, N, K, dim]``; the compiled forms read them fastest when stored
    candidate-major (``ActionBox.sample(..., candidate_major=True)``).
    """

    def __init__(self, fused: bool, hidden: int):
        self.fused = fused
        self.hidden = hidden
        if fused:
            self._best_and_min = torch.compile(_fused_best_candidate_and_min, dynamic=False, options=COMPILE_OPTIONS)
            # two graphs: in one, inductor inlines the decoder into the Q loop and recomputes it
            self._decode = torch.compile(_fused_decode, dynamic=False, options=COMPILE_OPTIONS)
            self._best_of = torch.compile(_fused_best_of, dynamic=False, options=COMPILE_OPTIONS)
        else:
            self._best_and_min = self._chunked(_best_candidate_and_min)
            self._best_decoded = self._chunked(_best_decoded)

    @torch.no_grad()
    def best_and_min(self, q_a, q_b, obs, candidates) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Over ``candidates: [Nc, N, K, A]``: the largest Q (min(Q^A, Q^B), or Q^A where
        ``q_b`` is None), its index and the smallest Q, each ``[Nc, N]``."""
        return self._best_and_min(q_a, q_b, obs, candidates)

    @torch.no_grad()
    def best_decoded(self, q_a, q_b, vae: ConditionalVAE, obs, z) -> tuple[torch.Tensor, torch.Tensor]:
        """The largest min(Q^A, Q^B) over the decoder's actions for ``z: [Nc, N, K, latent]``, and its index."""
        if self.fused:
            return self._best_of(q_a, q_b, obs, self._decode(vae, obs, z))
        return self._best_decoded(q_a, q_b, vae, obs, z)

    def _chunked(self, best_fn):
        """Eager ``best_fn`` walking the candidates (last-but-one dim) in chunks; the chunks'
        results combine into those of one call on all candidates."""

        def run(*args):
            candidates = args[-1]
            nc, n, k, _ = candidates.shape
            chunk = max(1, EAGER_CHUNK_ELEMENTS // (nc * n * self.hidden))
            best = None
            for start in range(0, k, chunk):
                out = best_fn(*args[:-1], candidates[:, :, start : start + chunk])
                if best is None:
                    best = list(out)
                    continue
                better = out[0] > best[0]
                best[0] = torch.where(better, out[0], best[0])
                best[1] = torch.where(better, out[1] + start, best[1])
                if len(out) > 2:
                    best[2] = torch.minimum(out[2], best[2])
            return tuple(best)

        return run

"""The processes that train one run together, as the update sees them (docs/distributed.md).

Each rank steps its share of the envs and runs the update on its own segments; whatever the update
takes over the batch is taken over every rank's, as the authors' MPI code does: gradients averaged
before each Adam step (mpi_utils.MpiAdamOptimizer: Allreduce SUM / size), the reward filter's and the
advantages' mean and variance over all envs (baselines' mpi_moments, utils.get_mean_and_std), the
logged means too. A world of one rank (`SOLO`) computes exactly what a single process always has,
without touching torch.distributed.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass

import torch
from torch import distributed as dist

from curiosity.config import RankLost


@contextlib.contextmanager
def collective(what: str):
    """Turn torch.distributed's errors into RankLost: a peer's death is a resumable stop, not a bug here."""
    try:
        yield
    except (RuntimeError, ConnectionError) as err:  # DistBackendError, DistNetworkError, gloo's read errors
        first = str(err).splitlines()[0][:300] if str(err) else type(err).__name__
        raise RankLost(f"rank lost: {what} failed ({first}): another rank of the run stopped or cannot be reached; "
                       "run the same command again: it resumes from the last checkpoint") from err  # fmt: skip


@dataclass(frozen=True)
class World:
    rank: int = 0
    size: int = 1

    @property
    def leader(self) -> bool:
        """Rank 0: the one that reads and writes the run's store, its checkpoints and its log."""
        return self.rank == 0

    def share(self, total: int) -> slice:
        """This rank's part of `total` envs (validation has checked that the size divides it)."""
        n = total // self.size
        return slice(self.rank * n, (self.rank + 1) * n)

    # -- statistics over the whole batch -----------------------------------------------------------

    def sum(self, values: torch.Tensor) -> torch.Tensor:
        """Element-wise sum over the ranks (float64 keeps the order of the partial sums from mattering), on
        the backend's device (NCCL takes GPU tensors only) and back."""
        if self.size == 1:
            return values
        total = values.detach().to(self.device(), torch.float64, copy=True)
        with collective("an all-reduce"):
            dist.all_reduce(total)
        return total.to(values.device, values.dtype)

    def mean(self, x: torch.Tensor) -> torch.Tensor:
        """The mean of x over every rank's elements (each rank holds as many)."""
        if self.size == 1:
            return x.mean()
        total = self.sum(torch.stack([x.double().sum(), torch.tensor(float(x.numel()), dtype=torch.float64,
                                                                      device=x.device)]))  # fmt: skip
        return (total[0] / total[1]).to(x.dtype)

    def var(self, x: torch.Tensor) -> torch.Tensor:
        """Population variance about the global mean, in two passes as mpi_moments computes it."""
        if self.size == 1:
            return x.var(unbiased=False)
        return self.mean((x.double() - self.mean(x.double())).square()).to(x.dtype)

    def std(self, x: torch.Tensor) -> torch.Tensor:
        return x.std(unbiased=False) if self.size == 1 else self.var(x).sqrt()

    def average(self, metrics: dict[str, float]) -> dict[str, float]:
        """Each rank's value of each metric, averaged (the ranks' minibatches are the same size)."""
        if self.size == 1 or not metrics:
            return metrics
        keys = sorted(metrics)
        total = self.sum(torch.tensor([metrics[k] for k in keys], dtype=torch.float64, device=self.device()))
        return {k: float(v) / self.size for k, v in zip(keys, total.tolist(), strict=True)}

    # -- the optimiser -----------------------------------------------------------------------------

    def average_gradients(self, params: list[torch.nn.Parameter]) -> None:
        """One all-reduce of every gradient, flattened, then / size: what MpiAdamOptimizer does before Adam."""
        if self.size == 1:
            return
        grads = [p.grad for p in params if p.grad is not None]
        flat = torch.cat([g.reshape(-1) for g in grads])
        with collective("the gradient all-reduce"):
            dist.all_reduce(flat)
        flat /= self.size
        offset = 0
        for g in grads:
            g.copy_(flat[offset : offset + g.numel()].view_as(g))
            offset += g.numel()

    # -- objects (rank 0's decisions, checkpoints, episodes) -----------------------------------------

    def broadcast_module(self, module: torch.nn.Module) -> None:
        """Rank 0's parameters and buffers (the observation statistics among them) on every rank."""
        if self.size == 1:
            return
        with collective("broadcasting the weights"), torch.no_grad():
            for tensor in module.state_dict().values():
                dist.broadcast(tensor, src=0)

    def from_leader(self, value=None):
        """Rank 0's `value` on every rank (any picklable object)."""
        if self.size == 1:
            return value
        box = [value]
        with collective("a broadcast from rank 0"):
            dist.broadcast_object_list(box, src=0, device=self.device())
        return box[0]

    def gather(self, value) -> list | None:
        """Every rank's `value`, in rank order, on rank 0 (None elsewhere)."""
        if self.size == 1:
            return [value]
        out = [None] * self.size if self.leader else None
        with collective("a gather to rank 0"):
            dist.gather_object(value, out, dst=0)
        return out

    def device(self) -> torch.device:
        """Where this backend's collectives take their tensors: NCCL's on the rank's GPU."""
        if self.size > 1 and dist.get_backend() == "nccl":
            return torch.device("cuda", torch.cuda.current_device())
        return torch.device("cpu")


SOLO = World()

"""DDP with 2 CPU processes (gloo) trains and matches one process on the same global batch."""
import os
import socket

import torch
import torch.multiprocessing as mp
from train_stubs import StubTask, memory_dataset, stub_config

from train.engine.trainer import Trainer


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _train(out_dir, batch_size, steps=3):
    torch.set_num_threads(1)
    torch.manual_seed(0)
    cfg = stub_config(out_dir, max_steps=steps, ckpt_every=0)
    cfg.data.batch_size = batch_size
    task = StubTask(dropout=0.0)
    tr = Trainer(cfg, task, memory_dataset(48, sources=2, weights=[0.5, 0.5]))
    tr.fit()
    grads = [p.grad.detach().clone() for p in task.model.parameters()]
    params = [p.detach().clone() for p in task.model.parameters()]
    return tr, params, grads


def _worker(rank, world, port, out_dir, result):
    os.environ.update(RANK=str(rank), LOCAL_RANK=str(rank), WORLD_SIZE=str(world),
                      MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
    tr, params, grads = _train(out_dir, batch_size=4)
    assert tr.dist.world_size == world and tr.dist.rank == rank
    if rank == 0:
        torch.save({"params": params, "grads": grads, "samples": tr.samples_seen}, result)
    import torch.distributed as dist

    dist.destroy_process_group()


def test_ddp_two_processes_match_single(tmp_path):
    result = str(tmp_path / "ddp.pt")
    mp.spawn(_worker, args=(2, _free_port(), str(tmp_path / "ddp"), result), nprocs=2, join=True)
    ddp = torch.load(result)
    for k in ("RANK", "WORLD_SIZE", "LOCAL_RANK"):
        os.environ.pop(k, None)
    _, params, grads = _train(str(tmp_path / "single"), batch_size=8)
    assert ddp["samples"] == 3 * 8
    for a, b in zip(ddp["grads"], grads):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-7)
    # Adam divides by sqrt(v): float rounding of tiny gradients shows at ~1e-5 after 3 steps of lr 1e-3
    for a, b in zip(ddp["params"], params):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-4)

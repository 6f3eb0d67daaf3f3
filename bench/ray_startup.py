"""Ray's startup on this machine: import, init (2 CPUs, no dashboard), first tasks, shutdown."""

import time

t = time.perf_counter()
import ray  # noqa: E402

print(f"import ray {time.perf_counter() - t:.1f} s")
t = time.perf_counter()
ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
print(f"ray.init {time.perf_counter() - t:.1f} s")


@ray.remote(num_cpus=1)
def torch_job(x):
    import torch

    return float(torch.ones(1)[0]) * x


t = time.perf_counter()
ray.get([torch_job.remote(i) for i in range(2)])
print(f"first 2 tasks (importing torch) {time.perf_counter() - t:.1f} s")
t = time.perf_counter()
ray.get([torch_job.remote(i) for i in range(2)])
print(f"next 2 tasks (warm workers) {time.perf_counter() - t:.2f} s")
t = time.perf_counter()
ray.shutdown()
print(f"shutdown {time.perf_counter() - t:.1f} s")

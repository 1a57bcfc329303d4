#include "utopia/distributed/group.h"

#include <unistd.h>

#include <cstdlib>
#include <set>
#include <thread>

#include <fmt/format.h>
#include <torch/torch.h>
#include <torch/csrc/distributed/c10d/ProcessGroupGloo.hpp>
#include <torch/csrc/distributed/c10d/TCPStore.hpp>

#include "utopia/core/errors.h"

namespace utopia::distributed {

namespace {

std::optional<std::string> variable(const char* name) {
  const char* v = std::getenv(name);
  if (v == nullptr || *v == '\0') return std::nullopt;
  return std::string(v);
}

int integer_variable(const char* name, int fallback, int lo, int hi) {
  auto v = variable(name);
  if (!v) return fallback;
  try {
    size_t used = 0;
    const long x = std::stol(*v, &used);
    if (used == v->size() && x >= lo && x <= hi) return static_cast<int>(x);
  } catch (const std::exception&) {
  }
  throw UserError(fmt::format(
      "the environment variable {} is \"{}\"; expected an integer in [{}, {}].", name, *v, lo, hi));
}

std::string host_name() {
  char buffer[256] = {};
  if (gethostname(buffer, sizeof(buffer) - 1) != 0) return "unknown host";
  return buffer;
}

std::vector<uint8_t> bytes(const std::string& s) { return {s.begin(), s.end()}; }
std::string text(const std::vector<uint8_t>& b) { return {b.begin(), b.end()}; }

std::string first_line(const std::string& s) { return s.substr(0, s.find('\n')); }

}  // namespace

std::optional<WorldInfo> world_from_environment() {
  const bool torchrun = variable("WORLD_SIZE").has_value();
  // Slurm's variables only inside an srun step: a batch script or an salloc shell has
  // SLURM_NTASKS too, but no ranks beside it.
  const bool srun = variable("SLURM_STEP_ID").has_value() && variable("SLURM_NTASKS").has_value();
  if (!torchrun && !srun) return std::nullopt;
  WorldInfo w;
  if (torchrun) {
    w.size = integer_variable("WORLD_SIZE", 1, 1, 1 << 20);
    w.rank = integer_variable("RANK", 0, 0, w.size - 1);
    w.local_rank = integer_variable("LOCAL_RANK", 0, 0, 1 << 20);
  } else {
    w.size = integer_variable("SLURM_NTASKS", 1, 1, 1 << 20);
    w.rank = integer_variable("SLURM_PROCID", 0, 0, w.size - 1);
    w.local_rank = integer_variable("SLURM_LOCALID", 0, 0, 1 << 20);
  }
  w.master_addr = variable("MASTER_ADDR").value_or(w.master_addr);
  w.master_port = integer_variable("MASTER_PORT", w.master_port, 1, 65535);
  return w;
}

struct Group::Impl {
  c10::intrusive_ptr<c10d::TCPStore> store;
  c10::intrusive_ptr<c10d::ProcessGroupGloo> gloo;
};

Group::Group(const WorldInfo& world, const GroupOptions& options)
    : rank_(world.rank), size_(world.size), timeout_(options.timeout), impl_(new Impl) {
  const std::string where = fmt::format("{}:{}", world.master_addr, world.master_port);
  try {
    c10d::TCPStoreOptions store_options;
    store_options.port = static_cast<std::uint16_t>(world.master_port);
    store_options.isServer = world.rank == 0;
    store_options.numWorkers = world.size;
    store_options.timeout = options.timeout;
    impl_->store = c10::make_intrusive<c10d::TCPStore>(world.master_addr, store_options);
    auto gloo_options = c10d::ProcessGroupGloo::Options::create(options.timeout);
    // The address this rank's peers reach it at: the master's when all ranks share a
    // host (loopback), else this host's own name.
    const bool loopback = world.master_addr == "127.0.0.1" || world.master_addr == "localhost";
    gloo_options->devices.push_back(
        loopback ? c10d::ProcessGroupGloo::createDeviceForHostname("127.0.0.1")
                 : c10d::ProcessGroupGloo::createDefaultDevice());
    gloo_options->threads = 1;
    impl_->gloo = c10::make_intrusive<c10d::ProcessGroupGloo>(impl_->store, world.rank, world.size,
                                                              gloo_options);
  } catch (const std::exception& e) {
    throw DistributedError(fmt::format(
        "rank {} of {} could not join the group at {} within {} s: {}", world.rank, world.size,
        where, std::chrono::duration_cast<std::chrono::seconds>(options.timeout).count(),
        first_line(e.what())));
  }
  members_ = allgather(fmt::format("{} (pid {})", host_name(), getpid()));
}

Group::~Group() = default;

void Group::fail(const std::string& what, const std::exception& e) {
  // Report in the store, then name the ranks that have not reported: those died or hang.
  std::string suspects;
  try {
    impl_->store->set(fmt::format("failed/{}", rank_), bytes("1"));
    std::set<int> silent;
    for (int r = 0; r < size_; ++r) silent.insert(r);
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(3);
    while (!silent.empty() && std::chrono::steady_clock::now() < deadline) {
      for (auto it = silent.begin(); it != silent.end();)
        it =
            impl_->store->check({fmt::format("failed/{}", *it)}) ? silent.erase(it) : std::next(it);
      if (!silent.empty()) std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
    for (int r : silent)
      suspects +=
          fmt::format("{}rank {} on {}", suspects.empty() ? "" : ", ", r,
                      members_.empty() ? std::string("?") : members_[static_cast<size_t>(r)]);
    if (suspects.empty()) suspects = "none named (every rank reported the failure)";
  } catch (const std::exception&) {
    suspects = fmt::format("rank 0 on {}, which holds the store (it does not answer)",
                           members_.empty() ? std::string("?") : members_[0]);
  }
  throw DistributedError(fmt::format(
      "rank {} of {}: {} failed ({}). Stopped answering: {}. A rank that died or hung past the "
      "timeout of {} s stops the run; its last whole checkpoint stays.",
      rank_, size_, what, first_line(e.what()), suspects,
      std::chrono::duration_cast<std::chrono::seconds>(timeout_).count()));
}

template <typename F>
void Group::guarded(const std::string& what, F&& f) {
  const auto started = std::chrono::steady_clock::now();
  try {
    f();
    all_.seconds +=
        std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();
  } catch (const DistributedError&) {
    throw;
  } catch (const std::exception& e) {
    fail(what, e);
  }
}

void Group::allreduce_sum(std::vector<torch::Tensor>& tensors) {
  for (auto& t : tensors) ring_sum(t);
}

// The ring algorithm (reduce-scatter, then all-gather: 2 (W - 1) steps, each sending
// 1/W of the tensor to the next rank) on c10d's point-to-point send and recv over the
// same Gloo pairs. Measured here on 2 ranks over loopback, a 125 KiB sum takes ~0.37 ms
// this way and 1.6-1.9 ms through ProcessGroupGloo::allreduce, whose work runs on a
// worker thread and waits on wake-ups between its steps. Each chunk's sum is made on one
// rank and copied to the others, so every rank ends with the same bits.
void Group::ring_sum(torch::Tensor& tensor) {
  ++all_.calls;
  all_.bytes += static_cast<int64_t>(tensor.nbytes());
  const int64_t n = tensor.numel();
  if (n < 4 * size_) {  // too small to cut into chunks: c10d's own allreduce
    std::vector<torch::Tensor> t = {tensor};
    guarded("an allreduce", [&] { impl_->gloo->allreduce(t)->wait(); });
    return;
  }
  torch::Tensor flat = tensor.view({-1});
  auto chunk = [&](int64_t i) {
    const int64_t c = ((i % size_) + size_) % size_;
    return flat.slice(0, c * n / size_, (c + 1) * n / size_);
  };
  const int right = (rank_ + 1) % size_, left = (rank_ + size_ - 1) % size_;
  // Tags unique to this sum and step (a peer may be one sum ahead on another pair).
  const int base = static_cast<int>((rings_++ % (1 << 20)) * (2 * size_));
  auto exchange = [&](int step, const torch::Tensor& out, const torch::Tensor& in) {
    std::vector<torch::Tensor> send = {out.contiguous()}, recv = {in};
    auto sent = impl_->gloo->send(send, right, base + step);
    auto received = impl_->gloo->recv(recv, left, base + step);
    received->wait(timeout_);
    sent->wait(timeout_);
  };
  guarded("an allreduce", [&] {
    torch::Tensor incoming;
    for (int s = 0; s < size_ - 1; ++s) {  // reduce-scatter: chunk rank - s - 1 ends here
      torch::Tensor target = chunk(rank_ - s - 1);
      if (!incoming.defined() || incoming.numel() != target.numel())
        incoming = torch::empty_like(target);
      exchange(s, chunk(rank_ - s), incoming);
      target.add_(incoming);
    }
    for (int s = 0; s < size_ - 1; ++s) {  // all-gather the summed chunks
      torch::Tensor target = chunk(rank_ - s);
      exchange(size_ - 1 + s, chunk(rank_ + 1 - s), target);
    }
  });
}

void Group::allreduce_max(torch::Tensor& tensor) {
  std::vector<torch::Tensor> t = {tensor};
  c10d::AllreduceOptions o;
  o.reduceOp = c10d::ReduceOp::MAX;
  guarded("an allreduce (max)", [&] { impl_->gloo->allreduce(t, o)->wait(); });
}

void Group::allreduce_min(torch::Tensor& tensor) {
  std::vector<torch::Tensor> t = {tensor};
  c10d::AllreduceOptions o;
  o.reduceOp = c10d::ReduceOp::MIN;
  guarded("an allreduce (min)", [&] { impl_->gloo->allreduce(t, o)->wait(); });
}

double Group::sum(double value) {
  std::vector<torch::Tensor> t = {torch::tensor({value}, torch::kFloat64)};
  allreduce_sum(t);
  return t[0].item<double>();
}

int64_t Group::sum(int64_t value) {
  std::vector<torch::Tensor> t = {torch::tensor({value}, torch::kInt64)};
  allreduce_sum(t);
  return t[0].item<int64_t>();
}

int64_t Group::max(int64_t value) {
  auto t = torch::tensor({value}, torch::kInt64);
  allreduce_max(t);
  return t.item<int64_t>();
}

int64_t Group::min(int64_t value) {
  auto t = torch::tensor({value}, torch::kInt64);
  allreduce_min(t);
  return t.item<int64_t>();
}

void Group::broadcast(std::vector<torch::Tensor>& tensors, int root) {
  c10d::BroadcastOptions o;
  o.rootRank = root;
  // One tensor per call: Gloo's broadcast takes a single tensor per process.
  for (auto& t : tensors) {
    std::vector<torch::Tensor> one = {t};
    guarded("a broadcast", [&] { impl_->gloo->broadcast(one, o)->wait(); });
  }
}

std::vector<std::string> Group::allgather(const std::string& mine) {
  const int64_t seq = gathers_++;
  std::vector<std::string> out(static_cast<size_t>(size_));
  guarded("an exchange through the store", [&] {
    impl_->store->set(fmt::format("gather/{}/{}", seq, rank_), bytes(mine));
    for (int r = 0; r < size_; ++r)
      out[static_cast<size_t>(r)] = text(impl_->store->get(fmt::format("gather/{}/{}", seq, r)));
    // Every rank has set this round's key, so each has read the last round's: drop ours.
    if (seq > 0) impl_->store->deleteKey(fmt::format("gather/{}/{}", seq - 1, rank_));
  });
  return out;
}

void Group::barrier() {
  guarded("a barrier", [&] { impl_->gloo->barrier()->wait(); });
}

}  // namespace utopia::distributed

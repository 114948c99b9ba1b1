// Units of work in worker processes (process_pool.hpp).
//
// The protocol, over two pipes per worker: the parent writes a unit's index (int32) and the
// worker answers with [int32 unit][int32 kind: 0 result, 1 exception][uint64 size][bytes]. The
// parent closes the worker's pipe when no unit is left, and the worker exits.
#include "process_pool.hpp"

#include <poll.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iostream>
#include <mutex>
#include <thread>

namespace billetmark::app {
namespace {

bool writeAll(int fd, const void* data, size_t n) {
  const char* p = static_cast<const char*>(data);
  while (n > 0) {
    const ssize_t w = ::write(fd, p, n);
    if (w < 0 && errno == EINTR) continue;
    if (w <= 0) return false;
    p += w;
    n -= static_cast<size_t>(w);
  }
  return true;
}

/// false at end of file or on an error before n bytes.
bool readAll(int fd, void* data, size_t n) {
  char* p = static_cast<char*>(data);
  while (n > 0) {
    const ssize_t r = ::read(fd, p, n);
    if (r < 0 && errno == EINTR) continue;
    if (r <= 0) return false;
    p += r;
    n -= static_cast<size_t>(r);
  }
  return true;
}

/// A result larger than this is a broken message, not a result.
constexpr std::uint64_t kMaxMessageBytes = std::uint64_t{1} << 32;

struct Worker {
  pid_t pid = -1;
  int to = -1;    ///< parent -> worker: unit indices
  int from = -1;  ///< worker -> parent: results
  int unit = -1;  ///< the unit it is working on (-1: none)
};

std::string howItEnded(int status) {
  if (WIFSIGNALED(status)) {
    const int s = WTERMSIG(status);
    const char* name = strsignal(s);
    return "worker process killed by signal " + std::to_string(s) + (name ? std::string(" (") + name + ")" : "");
  }
  if (WIFEXITED(status)) return "worker process exited with status " + std::to_string(WEXITSTATUS(status));
  return "worker process ended";
}

/// The worker's side: units until the parent closes its pipe.
[[noreturn]] void workerLoop(const ProcessPoolJobs& jobs, int in, int out) {
  try {
    if (jobs.worker_init) jobs.worker_init();
  } catch (const std::exception& e) {  // its unit is lost with this status; the parent says so
    std::cerr << "billetmark: worker process setup failed: " << e.what() << "\n";
    std::cerr.flush();
    ::_exit(3);
  }
  std::int32_t unit = 0;
  while (readAll(in, &unit, sizeof unit)) {
    std::int32_t kind = 0;
    std::string bytes;
    try {
      bytes = jobs.job(unit);
    } catch (const std::exception& e) {
      kind = 1;
      bytes = e.what();
    } catch (...) {
      kind = 1;
      bytes = "unknown exception";
    }
    const std::uint64_t size = bytes.size();
    if (!writeAll(out, &unit, sizeof unit) || !writeAll(out, &kind, sizeof kind) ||
        !writeAll(out, &size, sizeof size) || !writeAll(out, bytes.data(), bytes.size()))
      break;
  }
  std::cout.flush();
  std::cerr.flush();
  std::fflush(nullptr);
  ::_exit(0);
}

/// The pool's units on threads of this process (it already runs threads, so forking is unsafe).
void runJobsOnThreads(const ProcessPoolJobs& jobs) {
  std::mutex mutex;
  runOnThreads(jobs.count, jobs.processes, [&](int i) {
    std::string bytes, error;
    bool ok = true;
    try {
      bytes = jobs.job(i);
    } catch (const std::exception& e) {
      ok = false;
      error = e.what();
    } catch (...) {
      ok = false;
      error = "unknown exception";
    }
    std::lock_guard<std::mutex> lock(mutex);
    if (ok)
      jobs.done(i, std::move(bytes));
    else
      jobs.failed(i, error);
  });
}

}  // namespace

void runOnThreads(int count, int threads, const std::function<void(int)>& unit) {
  std::mutex mutex;
  int next = 0;
  auto worker = [&] {
    for (;;) {
      int i;
      {
        std::lock_guard<std::mutex> lock(mutex);
        if (next >= count) return;
        i = next++;
      }
      unit(i);
    }
  };
  const int n = std::max(1, std::min(threads, count));
  if (n == 1) {
    worker();
    return;
  }
  std::vector<std::thread> pool;
  for (int t = 0; t < n; ++t) pool.emplace_back(worker);
  for (auto& t : pool) t.join();
}

void rasterizeInCallingThread() { ::setenv("LP_NUM_THREADS", "0", 0); }

bool singleThreaded() {
  std::ifstream status("/proc/self/status");
  std::string line;
  while (std::getline(status, line))
    if (line.rfind("Threads:", 0) == 0) return std::stoi(line.substr(8)) == 1;
  return false;  // unknown: assume not
}

void runInProcesses(const ProcessPoolJobs& jobs) {
  if (jobs.count <= 0) return;
  const int n = std::max(1, std::min(jobs.processes, jobs.count));
  if (!singleThreaded()) {
    std::cerr << "billetmark: this process already runs threads; the " << jobs.count
              << " unit(s) run on threads of it instead of worker processes\n";
    runJobsOnThreads(jobs);
    return;
  }

  std::vector<Worker> workers;
  // A worker that dies leaves a closed pipe: writing to it must fail, not kill this process.
  // On the way out (an exception here included) SIGPIPE is as it was and no worker is left.
  struct Cleanup {
    std::vector<Worker>& workers;
    struct sigaction old_pipe {};
    explicit Cleanup(std::vector<Worker>& w) : workers(w) {
      struct sigaction ignore {};
      ignore.sa_handler = SIG_IGN;
      sigemptyset(&ignore.sa_mask);
      sigaction(SIGPIPE, &ignore, &old_pipe);
    }
    ~Cleanup() {
      for (Worker& w : workers) {
        if (w.to >= 0) ::close(w.to);
        if (w.from >= 0) ::close(w.from);
        if (w.pid > 0) {
          if (w.unit >= 0) ::kill(w.pid, SIGKILL);  // still working: only after an exception here
          int status = 0;
          while (::waitpid(w.pid, &status, 0) < 0 && errno == EINTR) {
          }
        }
      }
      sigaction(SIGPIPE, &old_pipe, nullptr);
    }
  } cleanup(workers);
  int next = 0;
  auto spawn = [&]() {
    int to[2], from[2];
    if (::pipe(to) != 0) throw std::runtime_error(std::string("worker pipe: ") + std::strerror(errno));
    if (::pipe(from) != 0) {
      ::close(to[0]);
      ::close(to[1]);
      throw std::runtime_error(std::string("worker pipe: ") + std::strerror(errno));
    }
    std::cout.flush();
    std::cerr.flush();
    std::fflush(nullptr);
    const pid_t pid = ::fork();
    if (pid < 0) {
      for (int fd : {to[0], to[1], from[0], from[1]}) ::close(fd);
      throw std::runtime_error(std::string("fork: ") + std::strerror(errno));
    }
    if (pid == 0) {
      // The other workers' pipe ends stay with the parent: held here, they would keep those
      // workers from ever seeing the end of their input.
      for (const Worker& w : workers) {
        if (w.to >= 0) ::close(w.to);
        if (w.from >= 0) ::close(w.from);
      }
      ::close(to[1]);
      ::close(from[0]);
      workerLoop(jobs, to[0], from[1]);
    }
    ::close(to[0]);
    ::close(from[1]);
    Worker w;
    w.pid = pid;
    w.to = to[1];
    w.from = from[0];
    workers.push_back(w);
  };
  auto give = [&](Worker& w) {
    if (next < jobs.count) {
      const std::int32_t u = next;
      if (writeAll(w.to, &u, sizeof u)) {
        w.unit = next++;
        return;
      }
    }
    ::close(w.to);  // nothing left (or the worker is gone): it ends
    w.to = -1;
  };

  for (int k = 0; k < n; ++k) spawn();
  for (Worker& w : workers) give(w);

  int active = static_cast<int>(workers.size());
  while (active > 0) {
    std::vector<pollfd> fds;
    std::vector<size_t> which;
    for (size_t k = 0; k < workers.size(); ++k) {
      if (workers[k].from < 0) continue;
      fds.push_back({workers[k].from, POLLIN, 0});
      which.push_back(k);
    }
    if (::poll(fds.data(), fds.size(), -1) < 0) {
      if (errno == EINTR) continue;
      throw std::runtime_error(std::string("poll: ") + std::strerror(errno));
    }
    for (size_t j = 0; j < fds.size(); ++j) {
      if (!(fds[j].revents & (POLLIN | POLLHUP | POLLERR))) continue;
      Worker& w = workers[which[j]];
      std::int32_t unit = -1, kind = 0;
      std::uint64_t size = 0;
      std::string bytes;
      const bool header = readAll(w.from, &unit, sizeof unit);
      bool got = header && readAll(w.from, &kind, sizeof kind) && readAll(w.from, &size, sizeof size);
      got = got && unit == w.unit && size <= kMaxMessageBytes;
      if (got) {
        bytes.resize(size);
        got = readAll(w.from, bytes.data(), size);
      }
      if (got) {
        w.unit = -1;
        if (kind == 0)
          jobs.done(unit, std::move(bytes));
        else
          jobs.failed(unit, bytes);
        give(w);
        continue;
      }
      // The worker has ended, or broke off a message (then it is stopped): reap it, and its
      // unit has no result.
      if (header) ::kill(w.pid, SIGKILL);
      ::close(w.from);
      w.from = -1;
      if (w.to >= 0) ::close(w.to);
      w.to = -1;
      int status = 0;
      while (::waitpid(w.pid, &status, 0) < 0 && errno == EINTR) {
      }
      w.pid = -1;
      --active;
      const int lost = w.unit;
      w.unit = -1;
      if (lost >= 0) jobs.failed(lost, howItEnded(status));
      if (next < jobs.count) {  // a replacement for the units left
        spawn();
        ++active;
        give(workers.back());
      }
    }
  }
}

}  // namespace billetmark::app

#pragma once
// Units of work run in worker processes forked from this one.
//
// Why processes and not threads: llvmpipe (OSMesa's renderer) rasterizes every GL context of a
// process through one queue on its screen, under one mutex. Trials on threads of one process
// take turns at that queue; trials in processes each have their own. On 2 cores, 24 trials of
// the nominal sweep took 100 s in 2 processes against 111 s on 3 threads (docs/figures.md,
// "A default trial, the line speed and a 200-trial sweep").
//
// fork() copies only the calling thread, so the pool must start before this process has
// started any thread or renderer; runInProcesses checks, and runs the units on threads of this
// process instead (with a note on stderr) when it has.

#include <cstdint>
#include <cstring>
#include <exception>
#include <functional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <type_traits>
#include <vector>

namespace billetmark::app {

/// A result's bytes on their way from a worker process: trivially copyable values as they lie
/// in memory (the same executable reads them), strings and vectors with their size first.
class ByteWriter {
 public:
  template <class T>
  void put(const T& v) {
    static_assert(std::is_trivially_copyable_v<T>, "put() copies bytes");
    bytes_.append(reinterpret_cast<const char*>(&v), sizeof(T));
  }
  void put(const std::string& s) {
    put(static_cast<std::uint64_t>(s.size()));
    bytes_.append(s);
  }
  template <class T>
  void put(const std::vector<T>& v) {
    put(static_cast<std::uint64_t>(v.size()));
    for (const T& x : v) put(x);
  }
  std::string take() { return std::move(bytes_); }

 private:
  std::string bytes_;
};

/// Reads what a ByteWriter wrote, in the same order; running past the end throws
/// std::runtime_error (a truncated message is an error, never a default value).
class ByteReader {
 public:
  explicit ByteReader(std::string_view bytes) : bytes_(bytes) {}
  template <class T>
  void get(T& v) {
    static_assert(std::is_trivially_copyable_v<T>, "get() copies bytes");
    need(sizeof(T));
    std::memcpy(&v, bytes_.data() + pos_, sizeof(T));
    pos_ += sizeof(T);
  }
  void get(std::string& s) {
    std::uint64_t n = 0;
    get(n);
    need(n);
    s.assign(bytes_.data() + pos_, n);
    pos_ += n;
  }
  template <class T>
  void get(std::vector<T>& v) {
    std::uint64_t n = 0;
    get(n);
    if (n > bytes_.size() - pos_) throw std::runtime_error("worker result: vector longer than the message");
    v.assign(n, T{});
    for (T& x : v) get(x);
  }
  bool atEnd() const { return pos_ == bytes_.size(); }

 private:
  void need(std::uint64_t n) const {
    if (n > bytes_.size() - pos_) throw std::runtime_error("worker result: message ends early");
  }
  std::string_view bytes_;
  size_t pos_ = 0;
};

struct ProcessPoolJobs {
  int count = 0;      ///< units 0 .. count - 1
  int processes = 1;  ///< worker processes (at most count); each takes the next unit when done
  /// In a worker: the unit's result, encoded. An exception becomes a `failed` call in the parent.
  std::function<std::string(int)> job;
  /// In a worker, once, before its first unit (environment for the renderer, say).
  std::function<void()> worker_init;
  /// In this process, one at a time, as each unit's result arrives (in the order they finish).
  std::function<void(int, std::string&&)> done;
  /// In this process: unit i has no result. `message` is the job's exception, or how its worker
  /// process ended ("worker process killed by signal 11 (Segmentation fault)", say). The pool
  /// starts a new worker for the units left.
  std::function<void(int, const std::string&)> failed;
};

/// Runs unit(0) .. unit(count - 1) on `threads` threads of this process (on this one alone when
/// that is 1), each thread taking the next index when it is done. `unit` must not throw.
void runOnThreads(int count, int threads, const std::function<void(int)>& unit);

/// For a worker process that renders (its worker_init): llvmpipe rasterizes in the calling
/// thread (LP_NUM_THREADS=0) unless the environment already says how. The processes keep the
/// cores busy; rasterizer threads would only hand each frame over and wait for it.
void rasterizeInCallingThread();

/// True when this process runs one thread only (fork() then copies all of it).
bool singleThreaded();

/// Runs every unit in worker processes forked from this one (at least one, however few units:
/// this process stays free of renderers), handing each worker the next unit when it returns a
/// result. Every unit ends in exactly one call of `done` or `failed`. Falls back to threads of
/// this process when it is not single-threaded. Throws std::runtime_error when it cannot
/// create a process or a pipe.
void runInProcesses(const ProcessPoolJobs& jobs);

/// The typed form: result i lands at index i whatever the order they finish in; `done(i, r)`
/// as each arrives; an exception from a job, or a worker that dies, is rethrown (the first by
/// index, as std::runtime_error with its message) once every unit has ended, unless `lost`
/// turns it into a result.
template <class R>
std::vector<R> runInProcesses(int count, int processes, const std::function<R(int)>& job,
                              const std::function<std::string(const R&)>& encode,
                              const std::function<R(const std::string&)>& decode,
                              const std::function<void(int, const R&)>& done,
                              const std::function<void()>& worker_init = {},
                              const std::function<R(int, const std::string&)>& lost = {}) {
  std::vector<R> results(static_cast<size_t>(count > 0 ? count : 0));
  std::vector<std::string> errors(results.size());
  std::vector<char> has_error(results.size(), 0);
  ProcessPoolJobs p;
  p.count = count;
  p.processes = processes;
  p.worker_init = worker_init;
  p.job = [&](int i) { return encode(job(i)); };
  p.done = [&](int i, std::string&& bytes) {
    try {
      results[static_cast<size_t>(i)] = decode(bytes);
    } catch (const std::exception& e) {
      errors[static_cast<size_t>(i)] = e.what();
      has_error[static_cast<size_t>(i)] = 1;
      return;
    }
    if (done) done(i, results[static_cast<size_t>(i)]);
  };
  p.failed = [&](int i, const std::string& message) {
    if (lost) {
      results[static_cast<size_t>(i)] = lost(i, message);
      if (done) done(i, results[static_cast<size_t>(i)]);
      return;
    }
    errors[static_cast<size_t>(i)] = message;
    has_error[static_cast<size_t>(i)] = 1;
  };
  runInProcesses(p);
  for (size_t i = 0; i < results.size(); ++i)
    if (has_error[i]) throw std::runtime_error(errors[i]);
  return results;
}

}  // namespace billetmark::app

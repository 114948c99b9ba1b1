// Units of work in forked worker processes (app/process_pool.hpp).
#include "process_pool.hpp"

#include <gtest/gtest.h>
#include <signal.h>
#include <unistd.h>

#include <atomic>
#include <cmath>
#include <condition_variable>
#include <map>
#include <mutex>
#include <set>
#include <stdexcept>
#include <thread>

namespace billetmark::app {
namespace {

struct Answer {
  int square = 0;
  long pid = 0;
};

std::string encodeAnswer(const Answer& a) {
  ByteWriter w;
  w.put(a.square);
  w.put(a.pid);
  return w.take();
}

Answer decodeAnswer(const std::string& bytes) {
  ByteReader r(bytes);
  Answer a;
  r.get(a.square);
  r.get(a.pid);
  if (!r.atEnd()) throw std::runtime_error("trailing bytes");
  return a;
}

TEST(ByteCodec, RoundTripsValuesStringsAndVectorsExactly) {
  ByteWriter w;
  w.put(0.1 + 0.2);
  w.put(std::string("a,b\n\0c", 6));
  w.put(std::vector<double>{1.0 / 3.0, -0.0, 1e-300});
  w.put(std::vector<std::string>{"x", ""});
  const std::string bytes = w.take();
  ByteReader r(bytes);
  double d = 0;
  std::string s;
  std::vector<double> v;
  std::vector<std::string> vs;
  r.get(d);
  r.get(s);
  r.get(v);
  r.get(vs);
  EXPECT_TRUE(r.atEnd());
  EXPECT_EQ(d, 0.1 + 0.2);
  EXPECT_EQ(s, std::string("a,b\n\0c", 6));
  ASSERT_EQ(v.size(), 3u);
  EXPECT_EQ(v[0], 1.0 / 3.0);
  EXPECT_TRUE(std::signbit(v[1]));
  EXPECT_EQ(v[2], 1e-300);
  EXPECT_EQ(vs, (std::vector<std::string>{"x", ""}));
}

TEST(ByteCodec, ATruncatedMessageThrows) {
  ByteWriter w;
  w.put(std::string("twelve bytes"));
  std::string bytes = w.take();
  bytes.resize(bytes.size() - 1);
  ByteReader r(bytes);
  std::string s;
  EXPECT_THROW(r.get(s), std::runtime_error);
  ByteReader empty("");
  int i = 0;
  EXPECT_THROW(empty.get(i), std::runtime_error);
  // A vector's size larger than the message is refused before anything is allocated.
  ByteWriter big;
  big.put(static_cast<std::uint64_t>(1) << 60);
  const std::string b = big.take();
  ByteReader rb(b);
  std::vector<double> v;
  EXPECT_THROW(rb.get(v), std::runtime_error);
}

TEST(ProcessPool, EveryUnitLandsAtItsIndexFromWorkerProcesses) {
  ASSERT_TRUE(singleThreaded());
  const long parent = static_cast<long>(::getpid());
  std::vector<int> order;
  const std::vector<Answer> out = runInProcesses<Answer>(
      23, 3, [](int i) { return Answer{i * i, static_cast<long>(::getpid())}; }, encodeAnswer, decodeAnswer,
      [&](int i, const Answer&) { order.push_back(i); });
  ASSERT_EQ(out.size(), 23u);
  std::set<long> pids;
  for (int i = 0; i < 23; ++i) {
    EXPECT_EQ(out[static_cast<size_t>(i)].square, i * i);
    EXPECT_NE(out[static_cast<size_t>(i)].pid, parent) << "unit " << i << " ran in the parent";
    pids.insert(out[static_cast<size_t>(i)].pid);
  }
  EXPECT_GE(pids.size(), 2u);
  EXPECT_LE(pids.size(), 3u);
  EXPECT_EQ(order.size(), 23u);
  EXPECT_EQ(std::set<int>(order.begin(), order.end()).size(), 23u);
  EXPECT_TRUE(singleThreaded());  // the pool left no thread behind
}

TEST(ProcessPool, AWorkerThatDiesLosesOnlyItsUnitAndIsReplaced) {
  std::map<int, std::string> lost;
  std::set<long> pids;
  ProcessPoolJobs p;
  p.count = 12;
  p.processes = 2;
  p.job = [](int i) -> std::string {
    if (i == 0 || i == 1 || i == 9) ::raise(SIGKILL);  // the first two are both first workers'
    return encodeAnswer({i * i, static_cast<long>(::getpid())});
  };
  std::vector<int> done;
  p.done = [&](int i, std::string&& bytes) {
    const Answer a = decodeAnswer(bytes);
    EXPECT_EQ(a.square, i * i);
    pids.insert(a.pid);
    done.push_back(i);
  };
  p.failed = [&](int i, const std::string& m) { lost[i] = m; };
  runInProcesses(p);
  EXPECT_EQ(done.size(), 9u);
  ASSERT_EQ(lost.size(), 3u);
  for (int i : {0, 1, 9}) {
    ASSERT_TRUE(lost.count(i));
    EXPECT_NE(lost[i].find("signal 9"), std::string::npos) << lost[i];
  }
  // Both first workers died on their first units: the other units ran in new ones.
  EXPECT_FALSE(pids.empty());
}

TEST(ProcessPool, AJobsExceptionReachesTheParentWithItsMessage) {
  std::map<int, std::string> lost;
  ProcessPoolJobs p;
  p.count = 5;
  p.processes = 2;
  p.job = [](int i) -> std::string {
    if (i == 2) throw std::invalid_argument("unit two is malformed");
    return encodeAnswer({i, 0});
  };
  int done = 0;
  p.done = [&](int, std::string&&) { ++done; };
  p.failed = [&](int i, const std::string& m) { lost[i] = m; };
  runInProcesses(p);
  EXPECT_EQ(done, 4);
  ASSERT_EQ(lost.size(), 1u);
  EXPECT_EQ(lost[2], "unit two is malformed");

  // The typed form rethrows it once every unit has ended, unless `lost` makes it a result.
  const std::function<Answer(int)> job = [](int i) {
    if (i == 3) throw std::runtime_error("three failed");
    return Answer{i, 0};
  };
  EXPECT_THROW(
      {
        try {
          runInProcesses<Answer>(6, 2, job, encodeAnswer, decodeAnswer, {});
        } catch (const std::runtime_error& e) {
          EXPECT_STREQ(e.what(), "three failed");
          throw;
        }
      },
      std::runtime_error);
  const std::vector<Answer> out = runInProcesses<Answer>(6, 2, job, encodeAnswer, decodeAnswer, {}, {},
                                                         [](int, const std::string&) { return Answer{-1, 0}; });
  EXPECT_EQ(out[3].square, -1);
  EXPECT_EQ(out[5].square, 5);
}

TEST(ProcessPool, AWorkerWhoseSetupFailsLosesItsUnitWithItsExitStatus) {
  std::map<int, std::string> lost;
  ProcessPoolJobs p;
  p.count = 3;
  p.processes = 2;
  p.worker_init = [] { throw std::runtime_error("no renderer"); };
  p.job = [](int) { return std::string("never"); };
  int done = 0;
  p.done = [&](int, std::string&&) { ++done; };
  p.failed = [&](int i, const std::string& m) { lost[i] = m; };
  runInProcesses(p);  // ends: each unit gets one worker, and each of those ends
  EXPECT_EQ(done, 0);
  ASSERT_EQ(lost.size(), 3u);
  for (const auto& [i, m] : lost) EXPECT_EQ(m, "worker process exited with status 3") << "unit " << i;
  EXPECT_TRUE(singleThreaded());
}

TEST(ProcessPool, WorkerInitRunsInEachWorkerNotInTheParent) {
  ::unsetenv("BILLETMARK_POOL_TEST");
  ProcessPoolJobs p;
  p.count = 4;
  p.processes = 2;
  p.worker_init = [] { ::setenv("BILLETMARK_POOL_TEST", "set", 1); };
  p.job = [](int) {
    const char* v = std::getenv("BILLETMARK_POOL_TEST");
    return std::string(v ? v : "unset");
  };
  std::vector<std::string> seen;
  p.done = [&](int, std::string&& s) { seen.push_back(s); };
  p.failed = [&](int i, const std::string& m) { ADD_FAILURE() << "unit " << i << ": " << m; };
  runInProcesses(p);
  EXPECT_EQ(seen, std::vector<std::string>(4, "set"));
  EXPECT_EQ(std::getenv("BILLETMARK_POOL_TEST"), nullptr);
}

TEST(ProcessPool, WithAThreadRunningItFallsBackToThreadsOfThisProcess) {
  std::mutex m;
  std::condition_variable cv;
  bool stop = false;
  std::thread other([&] {
    std::unique_lock<std::mutex> lock(m);
    cv.wait(lock, [&] { return stop; });
  });
  EXPECT_FALSE(singleThreaded());
  const long parent = static_cast<long>(::getpid());
  const std::vector<Answer> out = runInProcesses<Answer>(
      7, 3, [](int i) { return Answer{i * i, static_cast<long>(::getpid())}; }, encodeAnswer, decodeAnswer, {});
  {
    std::lock_guard<std::mutex> lock(m);
    stop = true;
  }
  cv.notify_one();
  other.join();
  for (int i = 0; i < 7; ++i) {
    EXPECT_EQ(out[static_cast<size_t>(i)].square, i * i);
    EXPECT_EQ(out[static_cast<size_t>(i)].pid, parent);
  }
}

TEST(ProcessPool, OneWorkerProcessRunsTheUnitsInOrderAndLeavesThisOneSingleThreaded) {
  ASSERT_TRUE(singleThreaded());
  const long parent = static_cast<long>(::getpid());
  std::vector<int> order;
  // A job that starts a thread (as a renderer does) leaves it in the worker, not here.
  const std::vector<Answer> out = runInProcesses<Answer>(
      5, 1,
      [](int i) {
        std::thread([] {}).join();
        return Answer{i, static_cast<long>(::getpid())};
      },
      encodeAnswer, decodeAnswer, [&](int i, const Answer&) { order.push_back(i); });
  EXPECT_EQ(order, (std::vector<int>{0, 1, 2, 3, 4}));
  for (const Answer& a : out) {
    EXPECT_NE(a.pid, parent);
    EXPECT_EQ(a.pid, out.front().pid);
  }
  EXPECT_TRUE(singleThreaded());
}

}  // namespace
}  // namespace billetmark::app

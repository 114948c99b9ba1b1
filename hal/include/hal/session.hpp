#pragma once
// Recorded sessions: every call the controller makes to the line's devices, with what came back
// and when, written to a folder (SessionRecorder), and played back to the controller by the
// `replay` devices (SessionReplay), which it cannot tell from the ones recorded.
//
// A session folder holds, per device, `calls_<role>.tsv` (one line per call: clock time at the
// call, the call, its arguments, the status, what it returned, the clock after it, how many
// clock events came before it, the device's message), `clock.tsv` (every read and every wait of
// the clock by the controller: the time read; the time asked and the time reached) and `frames/`
// (2D frames as PNG, 3D frames as 16-bit depth PNG and intensity PNG, lossless).
//
// Replay is exact, on the twin's clock and on the wall clock alike: the clock gives back the
// times read and reached in the recording, and each call must be the next recorded call of its
// device, after as many clock events and with the same arguments, and gets the recorded answer. A call that is not (the
// controller or the pipeline behaves differently from the recording) is a divergence, described
// in full; from there on that device answers by the clock: a frame is the next recorded frame
// that had come by then, anything else the recorded answer of its kind at that time (the
// manipulator's state is then the recorded robot's, not one that follows the new commands).
#include <memory>
#include <string>
#include <vector>

#include "hal/registry.hpp"

namespace billetmark::hal {

/// Wraps the devices of a line so that every call to them is recorded into a session folder.
class SessionRecorder {
 public:
  /// Creates `dir` (and dir/frames); wraps every device of `devices` (not owned: they must
  /// outlive the recorder). Returns nullptr with `error` set when the folder cannot be written.
  static std::unique_ptr<SessionRecorder> create(const std::string& dir, const AssembledDevices& devices,
                                                 std::string& error);
  ~SessionRecorder();
  SessionRecorder(const SessionRecorder&) = delete;
  SessionRecorder& operator=(const SessionRecorder&) = delete;

  /// The recording clock and devices, for the controller.
  AssembledDevices& devices();
  /// Flushes and closes the logs. "" or the first write error (a frame or log not written).
  std::string finish();
  /// The controller's reads and waits of the clock so far (a harness that stops the controller
  /// notes when, so that the replay stops it at the same point).
  long clockEvents() const;

 private:
  SessionRecorder();
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// The `replay` devices of a recorded session.
class SessionReplay {
 public:
  /// Reads the session's logs (frames are read when they are asked for). Returns nullptr with
  /// `error` naming the file and line when the folder is not a complete session.
  static std::unique_ptr<SessionReplay> open(const std::string& dir, std::string& error);
  ~SessionReplay();
  SessionReplay(const SessionReplay&) = delete;
  SessionReplay& operator=(const SessionReplay&) = delete;

  /// The replay clock and devices, for the controller.
  AssembledDevices& devices();
  /// The clock when the recording started and when it ended.
  double startS() const;
  double endS() const;
  /// The controller's reads and waits of the clock replayed so far.
  long clockEvents() const;
  /// Calls answered in the recorded order, and calls answered by the clock after a divergence.
  long callsReplayed() const;
  long callsDiverged() const;
  /// The first divergence of each device (and of the clock): the call and what the recording
  /// had there.
  std::vector<std::string> divergences() const;
  /// Recorded calls no one asked for by the end of the replay (per device, "" if none).
  std::vector<std::string> unreplayed() const;

 private:
  SessionReplay();
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace billetmark::hal

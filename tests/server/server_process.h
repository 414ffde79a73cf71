#pragma once

#include <fcntl.h>
#include <grpcpp/grpcpp.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <fstream>
#include <memory>
#include <sstream>
#include <stdexcept>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include "grpc/health/v1/health.grpc.pb.h"
#include "tests/testing/temp_dir.h"

namespace foresight::testing {

// The exit of a child process: its exit code, or the signal that killed it.
struct ProcessExit {
  bool exited = false;  // true: ended by exit(code); false: killed by `signal` (or still running)
  int code = -1;
  int signal = 0;
  double seconds = 0.0;  // from the request to stop until the exit was seen (Terminate only)
};

// Runs a program with `args`, stdout and stderr into `log_path`, and returns its pid. Throws
// std::runtime_error when fork fails. Everything the child needs is prepared before fork: the
// test process has gRPC threads, so the child only calls async-signal-safe functions.
inline pid_t Spawn(const std::string& program, const std::vector<std::string>& args,
                   const std::string& log_path) {
  std::vector<std::string> all = {program};
  all.insert(all.end(), args.begin(), args.end());
  std::vector<char*> argv;
  argv.reserve(all.size() + 1);
  for (std::string& a : all) argv.push_back(a.data());
  argv.push_back(nullptr);
  const int log_fd = open(log_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (log_fd < 0) throw std::runtime_error("cannot create " + log_path);
  const pid_t pid = fork();
  if (pid < 0) {
    close(log_fd);
    throw std::runtime_error("fork failed");
  }
  if (pid == 0) {
    dup2(log_fd, STDOUT_FILENO);
    dup2(log_fd, STDERR_FILENO);
    sigset_t none;
    sigemptyset(&none);
    sigprocmask(SIG_SETMASK, &none, nullptr);
    execv(argv[0], argv.data());
    _exit(127);
  }
  close(log_fd);
  return pid;
}

// Waits up to `limit` for `pid` to exit.
inline ProcessExit WaitExit(pid_t pid, std::chrono::milliseconds limit) {
  const auto start = std::chrono::steady_clock::now();
  ProcessExit e;
  for (;;) {
    int status = 0;
    const pid_t r = waitpid(pid, &status, WNOHANG);
    if (r == pid) {
      e.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
      if (WIFEXITED(status)) {
        e.exited = true;
        e.code = WEXITSTATUS(status);
      } else if (WIFSIGNALED(status)) {
        e.signal = WTERMSIG(status);
      }
      return e;
    }
    if (std::chrono::steady_clock::now() - start > limit) return e;
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
}

inline std::string ReadFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

// A real foresight-server process on 127.0.0.1 with a port of its choosing (--listen
// 127.0.0.1:0 --port-file), for end-to-end tests. Killed (SIGKILL) on destruction if still
// running. The waits are bounded so that a broken server fails the test instead of hanging it.
class ServerProcess {
 public:
  static constexpr std::chrono::seconds kStartLimit{60};

  // `listen`: HOST:PORT, by default a free loopback port.
  ServerProcess(const std::string& models_dir, const std::vector<std::string>& extra_args = {},
                const std::string& listen = "127.0.0.1:0")
      : log_path_(dir_.File("server.log")), port_file_(dir_.File("port")) {
    std::vector<std::string> args = {"--models",    models_dir, "--listen",    listen,
                                     "--port-file", port_file_, "--log-level", "debug"};
    args.insert(args.end(), extra_args.begin(), extra_args.end());
    pid_ = Spawn(FORESIGHT_SERVER_BIN, args, log_path_);
    const auto start = std::chrono::steady_clock::now();
    while (std::chrono::steady_clock::now() - start < kStartLimit) {
      const std::string text = ReadFile(port_file_);
      if (!text.empty()) {
        port_ = std::stoi(text);
        break;
      }
      int status = 0;
      if (waitpid(pid_, &status, WNOHANG) == pid_) {
        pid_ = -1;
        exit_status_ = status;
        break;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
  }

  ~ServerProcess() {
    if (pid_ > 0) {
      kill(pid_, SIGKILL);
      WaitExit(pid_, std::chrono::seconds(10));
    }
  }
  ServerProcess(const ServerProcess&) = delete;
  ServerProcess& operator=(const ServerProcess&) = delete;

  // True when the server is listening (its port file appeared before it exited).
  bool started() const { return port_ > 0; }
  int port() const { return port_; }
  std::string address() const { return "127.0.0.1:" + std::to_string(port_); }
  // What the server logged so far (stdout and stderr).
  std::string log() const { return ReadFile(log_path_); }
  // The wait status of a server that exited during start.
  int exit_status() const { return exit_status_; }
  // The process id (-1 once it has exited and been reaped).
  pid_t pid() const { return pid_; }

  // Sends SIGKILL and reaps the process.
  void Kill() {
    if (pid_ <= 0) return;
    kill(pid_, SIGKILL);
    WaitExit(pid_, std::chrono::seconds(10));
    pid_ = -1;
  }

  // The credentials of NewChannel and channel() (default: plaintext), e.g. TLS for a server
  // started with --tls-cert. Set before the first channel() call.
  void set_credentials(std::shared_ptr<grpc::ChannelCredentials> credentials) {
    credentials_ = std::move(credentials);
  }
  std::shared_ptr<grpc::Channel> NewChannel() const {
    return grpc::CreateChannel(address(), credentials_);
  }
  const std::shared_ptr<grpc::Channel>& channel() {
    if (!channel_) channel_ = NewChannel();
    return channel_;
  }

  // The health status of `service` ("" = the server), or UNKNOWN with `code` set on an RPC error.
  grpc::health::v1::HealthCheckResponse::ServingStatus Health(const std::string& service,
                                                              grpc::StatusCode* code = nullptr) {
    auto stub = grpc::health::v1::Health::NewStub(channel());
    grpc::ClientContext ctx;
    ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(10));
    grpc::health::v1::HealthCheckRequest req;
    req.set_service(service);
    grpc::health::v1::HealthCheckResponse resp;
    const grpc::Status s = stub->Check(&ctx, req, &resp);
    if (code) *code = s.error_code();
    return s.ok() ? resp.status() : grpc::health::v1::HealthCheckResponse::UNKNOWN;
  }

  // Polls until `service` is SERVING; false after kStartLimit.
  bool WaitServing(const std::string& service = "") {
    const auto start = std::chrono::steady_clock::now();
    while (std::chrono::steady_clock::now() - start < kStartLimit) {
      if (Health(service) == grpc::health::v1::HealthCheckResponse::SERVING) return true;
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    return false;
  }

  // Sends SIGTERM and waits up to `limit` for the exit.
  ProcessExit Terminate(std::chrono::milliseconds limit = std::chrono::seconds(30)) {
    if (pid_ <= 0) return {};
    kill(pid_, SIGTERM);
    const ProcessExit e = WaitExit(pid_, limit);
    if (e.exited || e.signal != 0) pid_ = -1;
    return e;
  }

 private:
  TempDir dir_;
  std::string log_path_;
  std::string port_file_;
  pid_t pid_ = -1;
  int port_ = 0;
  int exit_status_ = 0;
  std::shared_ptr<grpc::ChannelCredentials> credentials_ = grpc::InsecureChannelCredentials();
  std::shared_ptr<grpc::Channel> channel_;
};

}  // namespace foresight::testing

#pragma once

#include <arpa/inet.h>
#include <netinet/in.h>
#include <signal.h>
#include <sys/socket.h>
#include <unistd.h>

#include <chrono>
#include <fstream>
#include <regex>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "tests/server/server_process.h"
#include "tests/testing/temp_dir.h"

namespace foresight::testing {

// A loopback TCP port that was free a moment ago (bound to port 0, then released).
inline int FreePort() {
  const int fd = socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
  if (fd < 0) throw std::runtime_error("socket failed");
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  addr.sin_port = 0;
  socklen_t len = sizeof(addr);
  if (bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) != 0 ||
      getsockname(fd, reinterpret_cast<sockaddr*>(&addr), &len) != 0) {
    close(fd);
    throw std::runtime_error("cannot find a free port");
  }
  const int port = ntohs(addr.sin_port);
  close(fd);
  return port;
}

// Whether something accepts TCP connections on 127.0.0.1:port.
inline bool Accepts(int port) {
  const int fd = socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
  if (fd < 0) return false;
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  addr.sin_port = htons(static_cast<uint16_t>(port));
  const bool ok = connect(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) == 0;
  close(fd);
  return ok;
}

// nginx (Debian's, FORESIGHT_NGINX_BIN) running the shipped configuration, deploy/nginx/nginx.conf
// with deploy/nginx/grpc-proxy.conf, in front of `replicas` (HOST:PORT each, in place of the
// compose service names) on a free loopback port. One process (master_process off) so that a
// kill ends all of it; killed on destruction.
class NginxProcess {
 public:
  static constexpr std::chrono::seconds kStartLimit{30};

  explicit NginxProcess(const std::vector<std::string>& replicas) : port_(FreePort()) {
    std::string conf = ReadFile(std::string(FORESIGHT_SOURCE_DIR) + "/deploy/nginx/nginx.conf");
    if (conf.empty()) throw std::runtime_error("deploy/nginx/nginx.conf is missing");
    // The upstream servers, in order.
    std::string servers;
    for (const std::string& r : replicas) {
      servers += "        server " + r + " max_fails=1 fail_timeout=2s;\n";
    }
    conf = Replace(conf, std::regex("( *server replica[0-9]+:50051[^\n]*\n)+"), servers);
    conf = Replace(conf, std::regex("listen 50051 http2;"),
                   "listen 127.0.0.1:" + std::to_string(port_) + " http2;");
    conf =
        Replace(conf, std::regex("include /etc/nginx/foresight/grpc-proxy.conf;"),
                "include " + std::string(FORESIGHT_SOURCE_DIR) + "/deploy/nginx/grpc-proxy.conf;");
    conf = Replace(conf, std::regex("pid /tmp/nginx.pid;"),
                   "pid " + dir_.File("nginx.pid") + ";\ndaemon off;\nmaster_process off;");
    const std::string temp = dir_.path();
    conf = Replace(conf, std::regex("http \\{\n"),
                   "http {\n    client_body_temp_path " + temp + "/body;\n    proxy_temp_path " +
                       temp + "/proxy;\n    fastcgi_temp_path " + temp + "/fastcgi;\n" +
                       "    uwsgi_temp_path " + temp + "/uwsgi;\n    scgi_temp_path " + temp +
                       "/scgi;\n");
    conf_path_ = dir_.Write("nginx.conf", conf);
    log_path_ = dir_.File("nginx.log");
    pid_ = Spawn(FORESIGHT_NGINX_BIN, {"-p", dir_.path(), "-c", conf_path_, "-e", "stderr"},
                 log_path_);
    const auto start = std::chrono::steady_clock::now();
    while (std::chrono::steady_clock::now() - start < kStartLimit) {
      if (Accepts(port_)) {
        started_ = true;
        break;
      }
      const ProcessExit e = WaitExit(pid_, std::chrono::milliseconds(0));
      if (e.exited || e.signal != 0) {
        pid_ = -1;
        break;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
  }

  ~NginxProcess() {
    if (pid_ > 0) {
      kill(pid_, SIGKILL);
      WaitExit(pid_, std::chrono::seconds(10));
    }
  }
  NginxProcess(const NginxProcess&) = delete;
  NginxProcess& operator=(const NginxProcess&) = delete;

  bool started() const { return started_; }
  int port() const { return port_; }
  std::string address() const { return "127.0.0.1:" + std::to_string(port_); }
  // nginx's error log and access log (both go to its stdout/stderr file).
  std::string log() const {
    return ReadFile(log_path_) + "\n--- nginx.conf:\n" + ReadFile(conf_path_);
  }

  std::shared_ptr<grpc::Channel> NewChannel() const {
    return grpc::CreateChannel(address(), grpc::InsecureChannelCredentials());
  }

 private:
  static std::string Replace(const std::string& text, const std::regex& what,
                             const std::string& with) {
    if (!std::regex_search(text, what)) {
      throw std::runtime_error("deploy/nginx/nginx.conf no longer has the line the test replaces");
    }
    return std::regex_replace(text, what, with, std::regex_constants::format_first_only);
  }

  TempDir dir_;
  int port_ = 0;
  std::string conf_path_;
  std::string log_path_;
  pid_t pid_ = -1;
  bool started_ = false;
};

}  // namespace foresight::testing

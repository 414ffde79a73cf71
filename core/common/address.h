#pragma once

#include <arpa/inet.h>

#include <cstring>
#include <string>

namespace foresight {

// True when the host of a HOST:PORT network address ("[V6]:PORT" for IPv6) can only be reached
// from this machine: 127.0.0.0/8, ::1, "localhost", or a "unix:" / "unix-abstract:" socket.
// Everything else (0.0.0.0, [::], other addresses, host names, an IPv4-mapped IPv6 address) is
// not, so that a check built on it errs on the side of caution.
[[nodiscard]] inline bool IsLoopbackAddress(const std::string& address) {
  if (address.rfind("unix:", 0) == 0 || address.rfind("unix-abstract:", 0) == 0) return true;
  std::string host = address;
  if (!host.empty() && host.front() == '[') {
    const size_t close = host.find(']');
    host = close == std::string::npos ? host : host.substr(1, close - 1);
  } else if (const size_t colon = host.rfind(':'); colon != std::string::npos) {
    host = host.substr(0, colon);
  }
  if (host == "localhost") return true;
  in_addr v4{};
  if (inet_pton(AF_INET, host.c_str(), &v4) == 1) return (ntohl(v4.s_addr) >> 24) == 127;
  in6_addr v6{};
  static const in6_addr kLoopback = IN6ADDR_LOOPBACK_INIT;
  return inet_pton(AF_INET6, host.c_str(), &v6) == 1 &&
         std::memcmp(&v6, &kLoopback, sizeof v6) == 0;
}

}  // namespace foresight

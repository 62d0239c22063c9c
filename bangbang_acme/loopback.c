/* Loaded with LD_PRELOAD into the program's nodes (bangbang_acme/loopback.py): a bind() to the
 * wildcard address binds to loopback instead, so the Courier and Reverb servers, whose C++
 * listens on "[::]:port" with no host option, are reachable from this machine only.
 *   0.0.0.0                      -> 127.0.0.1
 *   :: on a dual-stack socket    -> ::ffff:127.0.0.1 (IPv4 loopback: where "localhost" names
 *                                   127.0.0.1 only, as on many hosts, ::1 would be unreachable)
 *   :: on an IPv6-only socket    -> ::1
 * Every other bind() is passed through unchanged. */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <netinet/in.h>
#include <string.h>
#include <sys/socket.h>

typedef int (*bind_function)(int, const struct sockaddr *, socklen_t);

int bind(int fd, const struct sockaddr *address, socklen_t length) {
  static bind_function real_bind = NULL;
  if (real_bind == NULL) real_bind = (bind_function)dlsym(RTLD_NEXT, "bind");
  if (address != NULL && address->sa_family == AF_INET &&
      length >= (socklen_t)sizeof(struct sockaddr_in)) {
    struct sockaddr_in ipv4;
    memcpy(&ipv4, address, sizeof ipv4);
    if (ipv4.sin_addr.s_addr == htonl(INADDR_ANY)) {
      ipv4.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
      return real_bind(fd, (const struct sockaddr *)&ipv4, sizeof ipv4);
    }
  } else if (address != NULL && address->sa_family == AF_INET6 &&
             length >= (socklen_t)sizeof(struct sockaddr_in6)) {
    struct sockaddr_in6 ipv6;
    memcpy(&ipv6, address, sizeof ipv6);
    if (IN6_IS_ADDR_UNSPECIFIED(&ipv6.sin6_addr)) {
      int v6_only = 0;
      socklen_t size = sizeof v6_only;
      if (getsockopt(fd, IPPROTO_IPV6, IPV6_V6ONLY, &v6_only, &size) == 0 && !v6_only) {
        static const unsigned char mapped[16] = {0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0xff, 0xff,
                                                 127, 0, 0, 1};
        memcpy(&ipv6.sin6_addr, mapped, sizeof mapped);
      } else {
        ipv6.sin6_addr = in6addr_loopback;
      }
      return real_bind(fd, (const struct sockaddr *)&ipv6, sizeof ipv6);
    }
  }
  return real_bind(fd, address, length);
}

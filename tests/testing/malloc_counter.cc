#include "tests/testing/malloc_counter.h"

#include <atomic>
#include <cerrno>
#include <cstddef>

#if defined(__SANITIZE_ADDRESS__)
#define FORESIGHT_MALLOC_COUNTER 0
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
#define FORESIGHT_MALLOC_COUNTER 0
#endif
#endif
#ifndef FORESIGHT_MALLOC_COUNTER
#if defined(__GLIBC__)
#define FORESIGHT_MALLOC_COUNTER 1
#else
#define FORESIGHT_MALLOC_COUNTER 0
#endif
#endif

namespace {
std::atomic<int> g_active{0};
std::atomic<long> g_count{0};
std::atomic<long> g_in_use{0};  // usable bytes of every live block, always tracked
std::atomic<long> g_peak{0};    // the largest g_in_use while a counter is active
}  // namespace

#if FORESIGHT_MALLOC_COUNTER
// glibc's real allocator entry points; the definitions below interpose the public names for the
// whole test executable and forward to them. The names are glibc's, reserved as they are.
// NOLINTBEGIN(bugprone-reserved-identifier)
extern "C" {
void* __libc_malloc(size_t size);
void* __libc_calloc(size_t n, size_t size);
void* __libc_realloc(void* p, size_t size);
void* __libc_memalign(size_t alignment, size_t size);
void __libc_free(void* p);
// NOLINTEND(bugprone-reserved-identifier)
size_t malloc_usable_size(void* p);

static inline void Gained(void* p, bool counted) {
  if (p == nullptr) return;
  const long now =
      g_in_use.fetch_add(static_cast<long>(malloc_usable_size(p)), std::memory_order_relaxed) +
      static_cast<long>(malloc_usable_size(p));
  if (g_active.load(std::memory_order_relaxed) > 0) {
    if (counted) g_count.fetch_add(1, std::memory_order_relaxed);
    long peak = g_peak.load(std::memory_order_relaxed);
    while (now > peak && !g_peak.compare_exchange_weak(peak, now, std::memory_order_relaxed)) {
    }
  }
}
static inline void Lost(void* p) {
  if (p != nullptr) {
    g_in_use.fetch_sub(static_cast<long>(malloc_usable_size(p)), std::memory_order_relaxed);
  }
}
void* malloc(size_t size) {
  void* p = __libc_malloc(size);
  Gained(p, true);
  return p;
}
void* calloc(size_t n, size_t size) {
  void* p = __libc_calloc(n, size);
  Gained(p, true);
  return p;
}
void* realloc(void* p, size_t size) {
  Lost(p);
  void* q = __libc_realloc(p, size);
  if (q == nullptr && size != 0) {
    Gained(p, false);  // the old block is still there
    return nullptr;
  }
  Gained(q, true);
  return q;
}
void free(void* p) {
  Lost(p);
  __libc_free(p);
}
void* memalign(size_t alignment, size_t size) {
  void* p = __libc_memalign(alignment, size);
  Gained(p, true);
  return p;
}
void* aligned_alloc(size_t alignment, size_t size) { return memalign(alignment, size); }
int posix_memalign(void** out, size_t alignment, size_t size) {
  void* p = memalign(alignment, size);
  if (p == nullptr) return ENOMEM;
  *out = p;
  return 0;
}
}
#endif

namespace foresight::testing {
namespace {
std::atomic<long> g_base{0};
}  // namespace

MallocCounter::MallocCounter() {
  g_count.store(0);
  g_base.store(g_in_use.load());
  g_peak.store(g_in_use.load());
  g_active.fetch_add(1);
}
MallocCounter::~MallocCounter() { g_active.fetch_sub(1); }
long MallocCounter::count() const { return g_count.load(); }
long MallocCounter::peak_bytes() const { return g_peak.load() - g_base.load(); }
bool MallocCounter::supported() { return FORESIGHT_MALLOC_COUNTER != 0; }

}  // namespace foresight::testing

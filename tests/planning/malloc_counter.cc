#include "tests/planning/malloc_counter.h"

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
}  // namespace

#if FORESIGHT_MALLOC_COUNTER
// glibc's real allocator entry points; the definitions below interpose the public names for the
// whole test executable and forward to them.
extern "C" {
void* __libc_malloc(size_t size);
void* __libc_calloc(size_t n, size_t size);
void* __libc_realloc(void* p, size_t size);
void* __libc_memalign(size_t alignment, size_t size);

static inline void Note() {
  if (g_active.load(std::memory_order_relaxed) > 0) g_count.fetch_add(1, std::memory_order_relaxed);
}
void* malloc(size_t size) {
  Note();
  return __libc_malloc(size);
}
void* calloc(size_t n, size_t size) {
  Note();
  return __libc_calloc(n, size);
}
void* realloc(void* p, size_t size) {
  Note();
  return __libc_realloc(p, size);
}
void* memalign(size_t alignment, size_t size) {
  Note();
  return __libc_memalign(alignment, size);
}
void* aligned_alloc(size_t alignment, size_t size) {
  Note();
  return __libc_memalign(alignment, size);
}
int posix_memalign(void** out, size_t alignment, size_t size) {
  Note();
  void* p = __libc_memalign(alignment, size);
  if (p == nullptr) return ENOMEM;
  *out = p;
  return 0;
}
}
#endif

namespace foresight::planning::testing {

MallocCounter::MallocCounter() {
  g_count.store(0);
  g_active.fetch_add(1);
}
MallocCounter::~MallocCounter() { g_active.fetch_sub(1); }
long MallocCounter::count() const { return g_count.load(); }
bool MallocCounter::supported() { return FORESIGHT_MALLOC_COUNTER != 0; }

}  // namespace foresight::planning::testing

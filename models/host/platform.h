/* The binaries folder and library suffix of this platform (FMI 2.0 sec. 2.1.5, FMI 3.0
 * sec. 2.5.1.1). */
#ifndef HOST_PLATFORM_H
#define HOST_PLATFORM_H

#if defined(__APPLE__)
#define LIB_SUFFIX ".dylib"
#define PLATFORM2 "darwin64"
#if defined(__aarch64__)
#define PLATFORM3 "aarch64-darwin"
#else
#define PLATFORM3 "x86_64-darwin"
#endif
#elif defined(__linux__)
#define LIB_SUFFIX ".so"
#if defined(__x86_64__)
#define PLATFORM2 "linux64"
#define PLATFORM3 "x86_64-linux"
#elif defined(__aarch64__)
#define PLATFORM2 "linux64"
#define PLATFORM3 "aarch64-linux"
#else
#define PLATFORM2 "linux32"
#define PLATFORM3 "x86-linux"
#endif
#else
#error "cosim-host: unsupported platform (Linux or macOS)"
#endif

#include <stddef.h>

/* dlopen <dir>/binaries/<platform>/<id><suffix>; NULL with a message naming what the FMU
 * has instead */
void *load_binary(const char *dir, const char *platform, const char *id, char *err, size_t err_size);
/* file URI of <dir>/resources (percent-encoded) */
void resource_uri(const char *dir, char *out, size_t size);

#endif

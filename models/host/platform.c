/* Finding and loading the FMU's binary. */
#define _POSIX_C_SOURCE 200809L
#include "platform.h"

#include <dirent.h>
#include <dlfcn.h>
#include <stdio.h>
#include <string.h>
#include <sys/stat.h>

void *load_binary(const char *dir, const char *platform, const char *id, char *err, size_t err_size) {
    char path[4096];
    struct stat st;
    void *lib;
    snprintf(path, sizeof path, "%s/binaries/%s/%s%s", dir, platform, id, LIB_SUFFIX);
    if (stat(path, &st) != 0) {
        char have[512] = "";
        char bin[4096];
        DIR *d;
        snprintf(bin, sizeof bin, "%s/binaries", dir);
        if ((d = opendir(bin))) {
            struct dirent *e;
            while ((e = readdir(d)))
                if (e->d_name[0] != '.' && strlen(have) + strlen(e->d_name) + 3 < sizeof have) {
                    if (have[0]) strcat(have, ", ");
                    strcat(have, e->d_name);
                }
            closedir(d);
        }
        snprintf(err, err_size, "binaries/%s/%s%s is not in the FMU (it has binaries for: %s)", platform, id,
                 LIB_SUFFIX, have[0] ? have : "no platform");
        return NULL;
    }
    lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) snprintf(err, err_size, "cannot load %s: %s", path, dlerror());
    return lib;
}

void resource_uri(const char *dir, char *out, size_t size) {
    static const char hex[] = "0123456789ABCDEF";
    size_t k = 0;
    char path[4096];
    snprintf(path, sizeof path, "%s/resources", dir);
    k += (size_t)snprintf(out, size, "file://");
    for (const unsigned char *p = (const unsigned char *)path; *p && k + 4 < size; p++) {
        if ((*p >= 'a' && *p <= 'z') || (*p >= 'A' && *p <= 'Z') || (*p >= '0' && *p <= '9') ||
            strchr("/-._~", *p)) {
            out[k++] = (char)*p;
        } else {
            out[k++] = '%';
            out[k++] = hex[*p >> 4];
            out[k++] = hex[*p & 15];
        }
    }
    out[k] = '\0';
}

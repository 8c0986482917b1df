/* The output CSV: a header "time,<name>,..." (an FMI 3 array: one column per element,
 * "y[0]", "A[0,1]" in row-major order), one row per output point. Float64 with 17
 * significant digits, Float32 with 9 (both exact), integers and Enumerations as integers,
 * Booleans as 0/1, Strings quoted, Binary as hexadecimal. */
#include <inttypes.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "host.h"

static void quoted(FILE *f, const char *s) {
    fputc('"', f);
    for (; s && *s; s++) {
        if (*s == '"') fputc('"', f);
        fputc(*s, f);
    }
    fputc('"', f);
}

static void header_name(FILE *f, const Variable *v, size_t element) {
    char name[2048];
    size_t k = (size_t)snprintf(name, sizeof name, "%s", v->name);
    if (v->n_dims) {
        size_t idx[MAX_DIMS], rest = element;
        for (int d = v->n_dims - 1; d >= 0; d--) {
            idx[d] = v->dim_size[d] ? rest % v->dim_size[d] : 0;
            rest = v->dim_size[d] ? rest / v->dim_size[d] : 0;
        }
        for (int d = 0; d < v->n_dims && k < sizeof name - 24; d++)
            k += (size_t)snprintf(name + k, sizeof name - k, "%s%zu", d ? "," : "[", idx[d]);
        snprintf(name + k, sizeof name - k, "]");
    }
    if (strpbrk(name, ",\"\n")) quoted(f, name);
    else fputs(name, f);
}

int output_open(Output *o, const char *path, Variable **vars, size_t n, char *err, size_t err_size) {
    FILE *f = strcmp(path, "-") ? fopen(path, "w") : stdout;
    memset(o, 0, sizeof *o);
    if (!f) {
        snprintf(err, err_size, "%s: cannot be written", path);
        return -1;
    }
    o->file = f;
    o->var = vars;
    o->n_var = n;
    for (size_t i = 0; i < n; i++) o->n_cells += vars[i]->count;
    o->buf = calloc(o->n_cells ? o->n_cells : 1, sizeof(Cell));
    fputs("time", f);
    for (size_t i = 0; i < n; i++)
        for (size_t e = 0; e < vars[i]->count; e++) {
            fputc(',', f);
            header_name(f, vars[i], e);
        }
    fputc('\n', f);
    return 0;
}

HostStatus output_row(Output *o, Fmu *f, double t) {
    FILE *out = o->file;
    Cell *c = o->buf;
    HostStatus worst = HS_OK;
    for (size_t i = 0; i < o->n_var; i++) {
        HostStatus s = f->api->get(f, o->var[i], c);
        if (s > worst) worst = s;
        if (s >= HS_ERROR) return s;
        c += o->var[i]->count;
    }
    fprintf(out, "%.17g", t);
    c = o->buf;
    for (size_t i = 0; i < o->n_var; i++) {
        const Variable *v = o->var[i];
        for (size_t e = 0; e < v->count; e++, c++) {
            fputc(',', out);
            switch (v->type) {
            case VT_FLOAT64: fprintf(out, "%.17g", c->f); break;
            case VT_FLOAT32: fprintf(out, "%.9g", c->f); break;
            case VT_INT8: case VT_INT16: case VT_INT32: case VT_INT64: case VT_ENUMERATION:
                fprintf(out, "%" PRId64, c->i);
                break;
            case VT_UINT8: case VT_UINT16: case VT_UINT32: case VT_UINT64: fprintf(out, "%" PRIu64, c->u); break;
            case VT_BOOLEAN: case VT_CLOCK: fputc(c->b ? '1' : '0', out); break;
            case VT_STRING: quoted(out, c->s); break;
            case VT_BINARY:
                for (size_t k = 0; k < c->size; k++) fprintf(out, "%02x", (unsigned char)c->s[k]);
                break;
            }
        }
    }
    fputc('\n', out);
    o->last_time = t;
    o->rows++;
    return worst;
}

void output_close(Output *o) {
    if (o->file && o->file != stdout) fclose(o->file);
    else if (o->file) fflush(o->file);
    for (size_t k = 0; k < o->n_cells; k++) free(o->buf[k].s);
    free(o->buf);
    memset(o, 0, sizeof *o);
}

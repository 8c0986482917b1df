/* The input CSV: a header "time,<column>,...", one row per time point (non-decreasing;
 * two rows at one time make a step there). A column is an input variable, or one element
 * "u[i]" / "A[i,j]" of an FMI 3 array input (row-major indices from 0). Between rows a
 * continuous Float input is interpolated linearly (or held, --interpolation hold); every
 * other input is held (the last row at or before t). Before the first row the first row
 * applies, after the last row the last. */
#define _POSIX_C_SOURCE 200809L
#include <ctype.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "host.h"

/* split one CSV line into fields (quotes with "" escapes; spaces around unquoted fields
 * trimmed); returns the number of fields, -1 for an unterminated quote */
static int split(char *line, char **field, int max) {
    int n = 0;
    char *p = line;
    for (;;) {
        while (*p == ' ' || *p == '\t') p++;
        if (n == max) return -2;
        if (*p == '"') {
            char *o = ++p;
            field[n++] = o;
            for (;;) {
                if (!*p) return -1;
                if (*p == '"' && p[1] == '"') { *o++ = '"'; p += 2; continue; }
                if (*p == '"') { p++; break; }
                *o++ = *p++;
            }
            *o = '\0';
            while (*p == ' ' || *p == '\t') p++;
            if (*p == ',') { p++; continue; }
            return *p ? -1 : n;
        }
        field[n++] = p;
        char *comma = strchr(p, ',');
        char *end = comma ? comma : p + strlen(p);
        char *q = end;
        while (q > p && isspace((unsigned char)q[-1])) q--;
        *q = '\0';
        if (!comma) return n;
        p = comma + 1;
    }
}

/* "name" or "name[i,j,...]" -> variable and element; 0 or -1 with a message */
static int column_of(ModelDescription *md, const char *head, Column *c, char *err, size_t n) {
    char name[1024];
    const char *br = strchr(head, '[');
    size_t len = br ? (size_t)(br - head) : strlen(head);
    if (len >= sizeof name) len = sizeof name - 1;
    memcpy(name, head, len);
    name[len] = '\0';
    c->var = md_find(md, head);
    c->element = 0;
    if (!c->var && br) { /* an element of an array: name[i,j,...] */
        Variable *v = md_find(md, name);
        const char *p = br + 1;
        size_t flat = 0;
        int d;
        for (d = 0; v && d < v->n_dims; d++) {
            char *end;
            size_t idx = strtoul(p, &end, 10);
            if (end == p || *end != (d + 1 < v->n_dims ? ',' : ']')) break;
            if (idx >= v->dim_size[d]) {
                snprintf(err, n, "column '%s': index %zu out of range (dimension %d of '%s' has size %zu)", head,
                         idx, d + 1, name, v->dim_size[d]);
                return -1;
            }
            flat = flat * v->dim_size[d] + idx;
            p = end + 1;
        }
        if (!v || !v->n_dims || d != v->n_dims || *p != '\0') {
            snprintf(err, n, "column '%s' is neither a variable of the FMU nor an element 'name[i,...]' of an "
                     "array variable", head);
            return -1;
        }
        c->var = v;
        c->element = flat;
    }
    if (!c->var) {
        snprintf(err, n, "column '%s' is not a variable of the FMU", head);
        return -1;
    }
    if (c->var->causality != CAUS_INPUT) {
        snprintf(err, n, "column '%s' is not an input of the FMU", head);
        return -1;
    }
    if (c->var->count != 1 && !br) {
        snprintf(err, n, "column '%s': '%s' is an array of %zu elements; give one column per element, e.g. "
                 "'%s[0]'", head, c->var->name, c->var->count, c->var->name);
        return -1;
    }
    return 0;
}

int table_read(const char *path, ModelDescription *md, bool linear, InputTable *t, char *err, size_t n) {
    FILE *f = fopen(path, "r");
    char *line = NULL, *field[4096];
    size_t cap = 0, rows_cap = 0;
    long lineno = 0;
    int rc = -1;
    memset(t, 0, sizeof *t);
    t->linear = linear;
    t->path = strdup(path);
    if (!f) {
        snprintf(err, n, "%s: cannot be opened", path);
        return -1;
    }
    while (getline(&line, &cap, f) >= 0) {
        lineno++;
        line[strcspn(line, "\r\n")] = '\0';
        if (line[0] == '\0') continue;
        int nf = split(line, field, 4096);
        if (nf < 0) {
            snprintf(err, n, "%s:%ld: %s", path, lineno, nf == -1 ? "an unterminated quoted field" : "too many columns");
            goto done;
        }
        if (!t->col) { /* the header */
            if (strcmp(field[0], "time") != 0) {
                snprintf(err, n, "%s:%ld: the first column must be 'time', not '%s'", path, lineno, field[0]);
                goto done;
            }
            t->n_col = (size_t)nf - 1;
            t->col = calloc(t->n_col ? t->n_col : 1, sizeof(Column));
            for (size_t j = 0; j < t->n_col; j++) {
                char what[4096];
                if (column_of(md, field[j + 1], &t->col[j], what, sizeof what)) {
                    snprintf(err, n, "%s:%ld: %s", path, lineno, what);
                    goto done;
                }
            }
            continue;
        }
        if ((size_t)nf != t->n_col + 1) {
            snprintf(err, n, "%s:%ld: %d fields, the header has %zu", path, lineno, nf, t->n_col + 1);
            goto done;
        }
        if (t->n_row == rows_cap) {
            rows_cap = rows_cap ? 2 * rows_cap : 64;
            t->time = realloc(t->time, rows_cap * sizeof(double));
            t->cell = realloc(t->cell, rows_cap * (t->n_col ? t->n_col : 1) * sizeof(Cell));
        }
        char *end;
        double time = strtod(field[0], &end);
        if (end == field[0] || *end || !isfinite(time)) {
            snprintf(err, n, "%s:%ld: time '%s' is not a number", path, lineno, field[0]);
            goto done;
        }
        if (t->n_row && time < t->time[t->n_row - 1]) {
            snprintf(err, n, "%s:%ld: time %g s is before the previous row's %g s", path, lineno, time,
                     t->time[t->n_row - 1]);
            goto done;
        }
        t->time[t->n_row] = time;
        for (size_t j = 0; j < t->n_col; j++) {
            Cell *c = &t->cell[t->n_row * t->n_col + j];
            memset(c, 0, sizeof *c);
            if (cell_parse(t->col[j].var, field[j + 1], c)) {
                snprintf(err, n, "%s:%ld: column '%s': '%s' is not a %s value", path, lineno, t->col[j].var->name,
                         field[j + 1], type_name(t->col[j].var->type, md->fmi_version));
                t->n_row++;
                goto done;
            }
        }
        t->n_row++;
    }
    if (!t->col) {
        snprintf(err, n, "%s: empty (no header)", path);
        goto done;
    }
    if (!t->n_row) {
        snprintf(err, n, "%s: no rows after the header", path);
        goto done;
    }
    rc = 0;
done:
    free(line);
    fclose(f);
    return rc;
}

void table_free(InputTable *t) {
    for (size_t k = 0; k < t->n_row * t->n_col; k++) free(t->cell[k].s);
    free(t->cell);
    free(t->time);
    free(t->col);
    free(t->path);
    memset(t, 0, sizeof *t);
}

/* the last row at or before time (0 before the first row) */
static size_t row_at(const InputTable *t, double time) {
    size_t lo = 0, hi = t->n_row;
    while (lo < hi) {
        size_t mid = (lo + hi) / 2;
        if (t->time[mid] <= time) lo = mid + 1;
        else hi = mid;
    }
    return lo ? lo - 1 : 0;
}

static bool interpolated(const InputTable *t, size_t j) {
    const Variable *v = t->col[j].var;
    return t->linear && v->continuous && (v->type == VT_FLOAT64 || v->type == VT_FLOAT32);
}

void table_value(const InputTable *t, size_t j, double time, Cell *c) {
    size_t k = row_at(t, time);
    *c = t->cell[k * t->n_col + j];
    if (interpolated(t, j) && time > t->time[k] && k + 1 < t->n_row && t->time[k + 1] > t->time[k]) {
        double a = t->cell[k * t->n_col + j].f, b = t->cell[(k + 1) * t->n_col + j].f;
        double w = (time - t->time[k]) / (t->time[k + 1] - t->time[k]);
        c->f = a + (b - a) * w;
    }
}

double table_next_time(const InputTable *t, double time) {
    for (size_t k = row_at(t, time); k < t->n_row; k++)
        if (t->time[k] > time) return t->time[k];
    return INFINITY;
}

static bool same(const Variable *v, const Cell *a, const Cell *b) {
    if (v->type == VT_STRING) return !strcmp(a->s ? a->s : "", b->s ? b->s : "");
    if (v->type == VT_BINARY) return a->size == b->size && (!a->size || !memcmp(a->s, b->s, a->size));
    double x = cell_number(v, a), y = cell_number(v, b);
    return x == y || (x != x && y != y);
}

bool table_discrete_change_at(const InputTable *t, double time) {
    size_t k = row_at(t, time);
    if (t->time[k] != time) return false;
    for (size_t j = 0; j < t->n_col; j++) {
        if (interpolated(t, j)) continue;
        /* the row before the first row at this time */
        size_t first = k;
        while (first > 0 && t->time[first - 1] == time) first--;
        if (first == 0) continue; /* applied at the start */
        if (!same(t->col[j].var, &t->cell[(first - 1) * t->n_col + j], &t->cell[k * t->n_col + j])) return true;
    }
    return false;
}

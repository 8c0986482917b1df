/* modelDescription.xml -> ModelDescription (FMI 2.0 sec. 2.2, FMI 3.0 sec. 2.4): the
 * interfaces, the default experiment and every variable with its type, causality,
 * variability, start value and (FMI 3) array dimensions. */
#define _POSIX_C_SOURCE 200809L
#include <ctype.h>
#include <errno.h>
#include <limits.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "host.h"
#include "xml.h"

static char *dup(const char *s) {
    if (!s) return NULL;
    size_t n = strlen(s) + 1;
    char *d = malloc(n);
    if (d) memcpy(d, s, n);
    return d;
}

static int number(const char *s, double *x) {
    char *end;
    if (!s) return 0;
    errno = 0;
    *x = strtod(s, &end);
    while (isspace((unsigned char)*end)) end++;
    return end != s && *end == '\0' && errno == 0;
}

static const struct { const char *name; VarType type; } FMI3_TYPES[] = {
    { "Float64", VT_FLOAT64 }, { "Float32", VT_FLOAT32 }, { "Int8", VT_INT8 }, { "UInt8", VT_UINT8 },
    { "Int16", VT_INT16 }, { "UInt16", VT_UINT16 }, { "Int32", VT_INT32 }, { "UInt32", VT_UINT32 },
    { "Int64", VT_INT64 }, { "UInt64", VT_UINT64 }, { "Boolean", VT_BOOLEAN }, { "String", VT_STRING },
    { "Binary", VT_BINARY }, { "Enumeration", VT_ENUMERATION }, { "Clock", VT_CLOCK },
};

const char *type_name(VarType t, int fmi_version) {
    if (fmi_version == 2) {
        switch (t) {
        case VT_FLOAT64: return "Real";
        case VT_INT32: return "Integer";
        case VT_BOOLEAN: return "Boolean";
        case VT_STRING: return "String";
        case VT_ENUMERATION: return "Enumeration";
        default: break;
        }
    }
    for (size_t i = 0; i < sizeof FMI3_TYPES / sizeof FMI3_TYPES[0]; i++)
        if (FMI3_TYPES[i].type == t) return FMI3_TYPES[i].name;
    return "?";
}

static int causality_of(const char *s, Causality *c) {
    static const struct { const char *n; Causality c; } names[] = {
        { "parameter", CAUS_PARAMETER }, { "calculatedParameter", CAUS_CALCULATED },
        { "input", CAUS_INPUT }, { "output", CAUS_OUTPUT }, { "local", CAUS_LOCAL },
        { "independent", CAUS_INDEPENDENT }, { "structuralParameter", CAUS_STRUCTURAL },
    };
    if (!s) { *c = CAUS_LOCAL; return 1; }
    for (size_t i = 0; i < sizeof names / sizeof names[0]; i++)
        if (!strcmp(s, names[i].n)) { *c = names[i].c; return 1; }
    return 0;
}

static int read_variable(ModelDescription *md, const XmlNode *e, Variable *v, char *err, size_t n) {
    const XmlNode *typed = e;
    const char *vr = xml_attr(e, "valueReference"), *var;
    v->name = dup(xml_attr(e, "name"));
    v->line = e->line;
    if (!v->name || !vr) {
        snprintf(err, n, "modelDescription.xml:%d: a variable without name or valueReference", e->line);
        return -1;
    }
    v->vr = (unsigned)strtoul(vr, NULL, 10);
    if (!causality_of(xml_attr(e, "causality"), &v->causality)) {
        snprintf(err, n, "modelDescription.xml:%d: '%s' has an unknown causality", e->line, v->name);
        return -1;
    }
    if (md->fmi_version == 2) {
        static const char *types[] = { "Real", "Integer", "Boolean", "String", "Enumeration" };
        static const VarType vt[] = { VT_FLOAT64, VT_INT32, VT_BOOLEAN, VT_STRING, VT_ENUMERATION };
        typed = NULL;
        for (size_t i = 0; i < 5 && !typed; i++)
            if ((typed = xml_child(e, types[i]))) v->type = vt[i];
        if (!typed) {
            snprintf(err, n, "modelDescription.xml:%d: '%s' has no type element", e->line, v->name);
            return -1;
        }
    } else {
        size_t i;
        for (i = 0; i < sizeof FMI3_TYPES / sizeof FMI3_TYPES[0]; i++)
            if (!strcmp(e->name, FMI3_TYPES[i].name)) break;
        v->type = FMI3_TYPES[i].type;
        for (size_t k = 0; k < e->n_child; k++) {
            const XmlNode *d = e->child[k];
            if (strcmp(d->name, "Dimension")) continue;
            if (v->n_dims == MAX_DIMS) {
                snprintf(err, n, "modelDescription.xml:%d: '%s' has more than %d dimensions", e->line, v->name,
                         MAX_DIMS);
                return -1;
            }
            const char *s = xml_attr(d, "start"), *r = xml_attr(d, "valueReference");
            if (s) v->dim_size[v->n_dims] = (size_t)strtoull(s, NULL, 10);
            else if (r) { v->dim_from_vr[v->n_dims] = true; v->dim_vr[v->n_dims] = (unsigned)strtoul(r, NULL, 10); }
            else {
                snprintf(err, n, "modelDescription.xml:%d: a Dimension of '%s' has neither start nor "
                         "valueReference", d->line, v->name);
                return -1;
            }
            v->n_dims++;
        }
    }
    var = xml_attr(e, "variability");
    /* default: continuous, which only a Real / Float can be */
    v->continuous = (v->type == VT_FLOAT64 || v->type == VT_FLOAT32) && (!var || !strcmp(var, "continuous"));
    v->start = dup(xml_attr(typed, "start"));
    v->count = 1;
    return 0;
}

static int read_interfaces(ModelDescription *md, const XmlNode *root) {
    const XmlNode *me = xml_child(root, "ModelExchange"), *cs = xml_child(root, "CoSimulation");
    md->me_id = me ? dup(xml_attr(me, "modelIdentifier")) : NULL;
    md->cs_id = cs ? dup(xml_attr(cs, "modelIdentifier")) : NULL;
    md->has_se = xml_child(root, "ScheduledExecution") != NULL;
    return (me && !md->me_id) || (cs && !md->cs_id) ? -1 : 0;
}

int md_read(const char *dir, ModelDescription *md, char *err, size_t err_size) {
    char path[4096];
    XmlNode *root;
    const XmlNode *mv, *ms, *de;
    const char *version;
    int rc = -1;
    memset(md, 0, sizeof *md);
    snprintf(path, sizeof path, "%s/modelDescription.xml", dir);
    root = xml_parse_file(path, err, err_size);
    if (!root) return -1;
    if (strcmp(root->name, "fmiModelDescription")) {
        snprintf(err, err_size, "%s: the root element is <%s>, not <fmiModelDescription>", path, root->name);
        goto done;
    }
    version = xml_attr(root, "fmiVersion");
    if (version && !strcmp(version, "2.0")) md->fmi_version = 2;
    else if (version && !strncmp(version, "3.", 2)) md->fmi_version = 3;
    else {
        snprintf(err, err_size, "%s: fmiVersion %s is not supported (2.0 or 3.x)", path, version ? version : "(none)");
        goto done;
    }
    md->model_name = dup(xml_attr(root, "modelName"));
    md->token = dup(xml_attr(root, md->fmi_version == 2 ? "guid" : "instantiationToken"));
    if (!md->token) {
        snprintf(err, err_size, "%s: no %s", path, md->fmi_version == 2 ? "guid" : "instantiationToken");
        goto done;
    }
    if (read_interfaces(md, root)) {
        snprintf(err, err_size, "%s: an interface element without modelIdentifier", path);
        goto done;
    }
    if (xml_attr(root, "numberOfEventIndicators"))
        md->n_event_indicators_md = (size_t)strtoull(xml_attr(root, "numberOfEventIndicators"), NULL, 10);
    if ((de = xml_child(root, "DefaultExperiment"))) {
        md->has_start = number(xml_attr(de, "startTime"), &md->start_time);
        md->has_stop = number(xml_attr(de, "stopTime"), &md->stop_time);
        md->has_step = number(xml_attr(de, "stepSize"), &md->step);
        md->has_tolerance = number(xml_attr(de, "tolerance"), &md->tolerance);
    }
    mv = xml_child(root, "ModelVariables");
    if (mv) {
        md->vars = calloc(mv->n_child ? mv->n_child : 1, sizeof(Variable));
        if (!md->vars) goto done;
        for (size_t i = 0; i < mv->n_child; i++) {
            const XmlNode *e = mv->child[i];
            if (md->fmi_version == 2 && strcmp(e->name, "ScalarVariable")) continue;
            if (read_variable(md, e, &md->vars[md->n_vars], err, err_size)) {
                md->n_vars++;
                goto done;
            }
            md->n_vars++;
        }
    }
    ms = xml_child(root, "ModelStructure");
    if (md->fmi_version == 2 && ms && xml_child(ms, "Derivatives"))
        md->n_states_md = xml_child(ms, "Derivatives")->n_child;
    rc = 0;
done:
    xml_free(root);
    return rc;
}

void md_free(ModelDescription *md) {
    for (size_t i = 0; i < md->n_vars; i++) {
        free(md->vars[i].name);
        free(md->vars[i].start);
    }
    free(md->vars);
    free(md->model_name);
    free(md->token);
    free(md->me_id);
    free(md->cs_id);
    memset(md, 0, sizeof *md);
}

Variable *md_find(ModelDescription *md, const char *name) {
    for (size_t i = 0; i < md->n_vars; i++)
        if (!strcmp(md->vars[i].name, name)) return &md->vars[i];
    return NULL;
}

Variable *md_find_vr(ModelDescription *md, VarType type, unsigned vr) {
    for (size_t i = 0; i < md->n_vars; i++) {
        Variable *v = &md->vars[i];
        bool same_kind = md->fmi_version == 3 || v->type == type ||
                         (type == VT_INT32 && v->type == VT_ENUMERATION) ||
                         (type == VT_ENUMERATION && v->type == VT_INT32);
        if (v->vr == vr && same_kind) return v;
    }
    return NULL;
}

int md_resolve_dims(ModelDescription *md, char *err, size_t err_size) {
    for (size_t i = 0; i < md->n_vars; i++) {
        Variable *v = &md->vars[i];
        size_t count = 1;
        for (int k = 0; k < v->n_dims; k++) {
            if (v->dim_from_vr[k]) {
                Variable *p = md_find_vr(md, VT_UINT64, v->dim_vr[k]);
                double size;
                if (!p || !number(p->start, &size) || size < 0 || size != floor(size)) {
                    snprintf(err, err_size, "modelDescription.xml:%d: dimension %d of '%s' refers to value "
                             "reference %u, which is not a structural parameter with a start value",
                             v->line, k + 1, v->name, v->dim_vr[k]);
                    return -1;
                }
                v->dim_size[k] = (size_t)size;
            }
            count *= v->dim_size[k];
        }
        v->count = count;
    }
    return 0;
}

void cell_clear(Cell *c) {
    free(c->s);
    memset(c, 0, sizeof *c);
}

static int hex_digit(char c) {
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}

int cell_parse(const Variable *v, const char *text, Cell *c) {
    char *end;
    cell_clear(c);
    errno = 0;
    switch (v->type) {
    case VT_FLOAT64: case VT_FLOAT32:
        c->f = strtod(text, &end);
        return end != text && *end == '\0' ? 0 : -1;
    case VT_INT8: case VT_INT16: case VT_INT32: case VT_INT64: case VT_ENUMERATION: {
        static const long long lo[] = { INT8_MIN, INT16_MIN, INT32_MIN }, hi[] = { INT8_MAX, INT16_MAX, INT32_MAX };
        long long x = strtoll(text, &end, 10);
        int k = v->type == VT_INT8 ? 0 : v->type == VT_INT16 ? 1 : v->type == VT_INT32 ? 2 : -1;
        if (end == text || *end != '\0' || errno || (k >= 0 && (x < lo[k] || x > hi[k]))) {
            /* a number written as a float, e.g. 2.0 */
            double d = strtod(text, &end);
            if (end == text || *end != '\0' || d != floor(d) || fabs(d) > 9.007199254740992e15) return -1;
            x = (long long)d;
            if (k >= 0 && (x < lo[k] || x > hi[k])) return -1;
        }
        c->i = x;
        return 0;
    }
    case VT_UINT8: case VT_UINT16: case VT_UINT32: case VT_UINT64: {
        static const unsigned long long hi[] = { UINT8_MAX, UINT16_MAX, UINT32_MAX, UINT64_MAX };
        int k = v->type == VT_UINT8 ? 0 : v->type == VT_UINT16 ? 1 : v->type == VT_UINT32 ? 2 : 3;
        if (strchr(text, '-')) return -1;
        unsigned long long x = strtoull(text, &end, 10);
        if (end == text || *end != '\0' || errno || x > hi[k]) return -1;
        c->u = x;
        return 0;
    }
    case VT_BOOLEAN: case VT_CLOCK:
        if (!strcmp(text, "1") || !strcmp(text, "true") || !strcmp(text, "1.0")) c->b = true;
        else if (!strcmp(text, "0") || !strcmp(text, "false") || !strcmp(text, "0.0")) c->b = false;
        else return -1;
        return 0;
    case VT_STRING:
        c->s = dup(text);
        return c->s ? 0 : -1;
    case VT_BINARY: {
        size_t n = strlen(text);
        if (n % 2) return -1;
        c->s = malloc(n / 2 + 1);
        if (!c->s) return -1;
        for (size_t k = 0; k < n / 2; k++) {
            int a = hex_digit(text[2 * k]), b = hex_digit(text[2 * k + 1]);
            if (a < 0 || b < 0) { cell_clear(c); return -1; }
            c->s[k] = (char)(a * 16 + b);
        }
        c->size = n / 2;
        return 0;
    }
    }
    return -1;
}

int value_parse(const Variable *v, const char *text, Cell *cells, char *err, size_t err_size) {
    if (v->type == VT_STRING && v->count == 1) {
        if (cell_parse(v, text, &cells[0]) == 0) return 0;
    } else {
        char *copy = dup(text), *save = NULL, *tok;
        size_t k = 0;
        for (tok = strtok_r(copy, " \t", &save); tok; tok = strtok_r(NULL, " \t", &save), k++) {
            if (k >= v->count || cell_parse(v, tok, &cells[k]) != 0) break;
        }
        free(copy);
        if (!tok && k == v->count) return 0;
    }
    snprintf(err, err_size, "'%s' takes %zu %s value%s, got \"%s\"", v->name, v->count,
             type_name(v->type, 3), v->count == 1 ? "" : "s", text);
    return -1;
}

double cell_number(const Variable *v, const Cell *c) {
    switch (v->type) {
    case VT_FLOAT64: case VT_FLOAT32: return c->f;
    case VT_INT8: case VT_INT16: case VT_INT32: case VT_INT64: case VT_ENUMERATION: return (double)c->i;
    case VT_UINT8: case VT_UINT16: case VT_UINT32: case VT_UINT64: return (double)c->u;
    case VT_BOOLEAN: case VT_CLOCK: return c->b ? 1.0 : 0.0;
    default: return NAN;
    }
}

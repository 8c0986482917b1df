/* cosim-host: options and setup (see host.h and README.md). */
#define _XOPEN_SOURCE 700
#include <limits.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "host.h"

static const char *USAGE =
    "usage: cosim-host [options] FMU_DIR\n"
    "Simulate an extracted FMI 2.0 / 3.0 FMU (the folder holding modelDescription.xml).\n"
    "  --interface cs|me          Co-Simulation or Model Exchange (default: cs if the FMU has it)\n"
    "  --start-time T             [s] (default: the DefaultExperiment's, else 0)\n"
    "  --stop-time T              [s] (default: the DefaultExperiment's, else start + 1)\n"
    "  --step H                   communication step / output interval [s] (default: the\n"
    "                             DefaultExperiment's stepSize, else (stop - start) / 500)\n"
    "  --solver rk45|euler        Model Exchange integrator (default rk45: Dormand-Prince 5(4))\n"
    "  --tolerance R              relative tolerance of rk45 (default: the DefaultExperiment's,\n"
    "                             else 1e-6); passed to the FMU when given here or there\n"
    "  --euler-step H             step of euler [s] (default: the output interval)\n"
    "  --start NAME=VALUE         a start value (repeatable; an array: values separated by spaces)\n"
    "  --input-file CSV           inputs: a 'time' column, then one column per input (element)\n"
    "  --interpolation linear|hold  continuous Float inputs between rows (default linear;\n"
    "                             other inputs are always held)\n"
    "  --output-file CSV          results (default: standard output)\n"
    "  --output-variables A,B,..  variables to record (default: every output)\n"
    "  --log-level info|warning|error  FMU messages printed (default warning; info also turns\n"
    "                             the FMU's debug logging on)\n";

static int usage_error(const char *fmt, const char *arg) {
    fputs("cosim-host: ", stderr);
    fprintf(stderr, fmt, arg);
    fputs("\n(cosim-host --help for the options)\n", stderr);
    return 2;
}

static int number(const char *s, double *x) {
    char *end;
    *x = strtod(s, &end);
    return end != s && *end == '\0';
}

int main(int argc, char **argv) {
    const char *dir = NULL, *input = NULL, *output = "-", *outvars = NULL, *iface = NULL;
    const char *starts[1024];
    size_t n_starts = 0;
    double start = 0, stop = 0, step = 0, tol = 0, euler = 0;
    bool has_start = false, has_stop = false, has_step = false, has_tol = false, has_euler = false, linear = true;
    Solver solver = SOLVER_RK45;
    int log_level = HS_WARNING;
    char err[2048], abs_dir[PATH_MAX];

    for (int i = 1; i < argc; i++) {
        const char *a = argv[i], *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (!strcmp(a, "--help") || !strcmp(a, "-h")) { fputs(USAGE, stdout); return 0; }
        if (a[0] != '-' || a[1] != '-') {
            if (dir) return usage_error("more than one FMU folder given ('%s')", a);
            dir = a;
            continue;
        }
        if (!v) return usage_error("%s needs a value", a);
        i++;
        if (!strcmp(a, "--interface")) iface = v;
        else if (!strcmp(a, "--start-time")) { if (!number(v, &start)) return usage_error("--start-time: '%s' is not a number", v); has_start = true; }
        else if (!strcmp(a, "--stop-time")) { if (!number(v, &stop)) return usage_error("--stop-time: '%s' is not a number", v); has_stop = true; }
        else if (!strcmp(a, "--step")) { if (!number(v, &step) || !(step > 0)) return usage_error("--step: '%s' is not a positive number", v); has_step = true; }
        else if (!strcmp(a, "--tolerance")) { if (!number(v, &tol) || !(tol > 0)) return usage_error("--tolerance: '%s' is not a positive number", v); has_tol = true; }
        else if (!strcmp(a, "--euler-step")) { if (!number(v, &euler) || !(euler > 0)) return usage_error("--euler-step: '%s' is not a positive number", v); has_euler = true; }
        else if (!strcmp(a, "--solver")) {
            if (!strcmp(v, "rk45")) solver = SOLVER_RK45;
            else if (!strcmp(v, "euler")) solver = SOLVER_EULER;
            else return usage_error("--solver: '%s' is not rk45 or euler", v);
        } else if (!strcmp(a, "--start")) {
            if (!strchr(v, '=')) return usage_error("--start: '%s' is not NAME=VALUE", v);
            if (n_starts == sizeof starts / sizeof starts[0]) return usage_error("too many --start options%s", "");
            starts[n_starts++] = v;
        } else if (!strcmp(a, "--input-file")) input = v;
        else if (!strcmp(a, "--interpolation")) {
            if (!strcmp(v, "linear")) linear = true;
            else if (!strcmp(v, "hold")) linear = false;
            else return usage_error("--interpolation: '%s' is not linear or hold", v);
        } else if (!strcmp(a, "--output-file")) output = v;
        else if (!strcmp(a, "--output-variables")) outvars = v;
        else if (!strcmp(a, "--log-level")) {
            if (!strcmp(v, "info")) log_level = HS_OK;
            else if (!strcmp(v, "warning")) log_level = HS_WARNING;
            else if (!strcmp(v, "error")) log_level = HS_ERROR;
            else return usage_error("--log-level: '%s' is not info, warning or error", v);
        } else return usage_error("unknown option %s", a);
    }
    if (!dir) return usage_error("no FMU folder given%s", "");
    if (!realpath(dir, abs_dir)) return usage_error("%s: no such folder", dir);

    ModelDescription md;
    if (md_read(abs_dir, &md, err, sizeof err)) return usage_error("%s", err);

    /* structural parameters first: they size the arrays */
    for (size_t i = 0; i < n_starts; i++) {
        char name[1024];
        const char *eq = strchr(starts[i], '=');
        snprintf(name, sizeof name, "%.*s", (int)(eq - starts[i]), starts[i]);
        Variable *v = md_find(&md, name);
        if (!v) return usage_error("--start: no variable '%s' in modelDescription.xml", name);
        if (v->causality == CAUS_STRUCTURAL) {
            free(v->start);
            v->start = strdup(eq + 1);
        }
    }
    if (md_resolve_dims(&md, err, sizeof err)) return usage_error("%s", err);

    Fmu fmu;
    memset(&fmu, 0, sizeof fmu);
    fmu.md = &md;
    fmu.dir = abs_dir;
    fmu.log_level = log_level;
    fmu.api = md.fmi_version == 2 ? &FMI2_API : &FMI3_API;
    if (!md.cs_id && !md.me_id)
        return usage_error("the FMU has %s, which this host does not run (Co-Simulation or Model Exchange)",
                           md.has_se ? "only Scheduled Execution" : "no interface");
    if (!iface) fmu.interface = md.cs_id ? IF_CS : IF_ME;
    else if (!strcmp(iface, "cs") && md.cs_id) fmu.interface = IF_CS;
    else if (!strcmp(iface, "me") && md.me_id) fmu.interface = IF_ME;
    else if (strcmp(iface, "cs") && strcmp(iface, "me")) return usage_error("--interface: '%s' is not cs or me", iface);
    else return usage_error("the FMU has no %s interface", !strcmp(iface, "cs") ? "Co-Simulation" : "Model Exchange");

    Settings s;
    memset(&s, 0, sizeof s);
    s.start_time = has_start ? start : md.has_start ? md.start_time : 0.0;
    s.stop_time = has_stop ? stop : md.has_stop ? md.stop_time : s.start_time + 1.0;
    if (!(s.stop_time > s.start_time)) return usage_error("the stop time must be after the start time%s", "");
    s.step = has_step ? step : md.has_step && md.step > 0 ? md.step : (s.stop_time - s.start_time) / 500.0;
    s.tolerance = has_tol ? tol : md.has_tolerance && md.tolerance > 0 ? md.tolerance : 1e-6;
    s.tolerance_defined = has_tol || (md.has_tolerance && md.tolerance > 0);
    s.fixed_step = has_euler ? euler : s.step;
    s.solver = solver;

    /* start values */
    s.start_var = calloc(n_starts ? n_starts : 1, sizeof(Variable *));
    s.start_value = calloc(n_starts ? n_starts : 1, sizeof(Cell *));
    for (size_t i = 0; i < n_starts; i++) {
        char name[1024];
        const char *eq = strchr(starts[i], '=');
        snprintf(name, sizeof name, "%.*s", (int)(eq - starts[i]), starts[i]);
        Variable *v = md_find(&md, name);
        if (v->causality == CAUS_STRUCTURAL) continue; /* applied through the dimensions */
        if (v->causality == CAUS_OUTPUT || v->causality == CAUS_LOCAL || v->causality == CAUS_INDEPENDENT ||
            v->causality == CAUS_CALCULATED) {
            if (v->causality != CAUS_OUTPUT && v->causality != CAUS_LOCAL)
                return usage_error("--start: '%s' cannot be given a start value", name);
        }
        s.start_value[s.n_start] = calloc(v->count, sizeof(Cell));
        if (value_parse(v, eq + 1, s.start_value[s.n_start], err, sizeof err)) return usage_error("--start: %s", err);
        s.start_var[s.n_start++] = v;
    }

    InputTable table;
    if (input) {
        if (table_read(input, &md, linear, &table, err, sizeof err)) return usage_error("%s", err);
        s.inputs = &table;
    }

    /* recorded variables */
    Variable **rec = calloc(md.n_vars ? md.n_vars : 1, sizeof(Variable *));
    size_t n_rec = 0;
    if (outvars) {
        char *list = strdup(outvars), *save = NULL;
        for (char *name = strtok_r(list, ",", &save); name; name = strtok_r(NULL, ",", &save)) {
            Variable *v = md_find(&md, name);
            if (!v) return usage_error("--output-variables: no variable '%s' in modelDescription.xml", name);
            if (v->type == VT_CLOCK) return usage_error("--output-variables: '%s' is a Clock", name);
            rec[n_rec++] = v;
        }
    } else {
        for (size_t i = 0; i < md.n_vars; i++)
            if (md.vars[i].causality == CAUS_OUTPUT && md.vars[i].type != VT_CLOCK) rec[n_rec++] = &md.vars[i];
    }
    Output out;
    if (output_open(&out, output, rec, n_rec, err, sizeof err)) return usage_error("%s", err);
    s.out = &out;

    char load_err[2048];
    if (fmu.api->load(&fmu, load_err, sizeof load_err)) {
        output_close(&out);
        return usage_error("%s", load_err);
    }
    int rc = simulate(&fmu, &s);
    output_close(&out);
    free(fmu.fn);
    if (input) table_free(&table);
    md_free(&md);
    return rc;
}

/* A minimal XML reader (see xml.h). */
#include "xml.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef struct {
    const char *s, *p, *path;
    int line;
    char *err;
    size_t err_size;
} Parser;

static void fail(Parser *ps, const char *what) {
    if (ps->err[0] == '\0') snprintf(ps->err, ps->err_size, "%s:%d: %s", ps->path, ps->line, what);
}

static void advance(Parser *ps, size_t n) {
    for (size_t i = 0; i < n && *ps->p; i++, ps->p++)
        if (*ps->p == '\n') ps->line++;
}

static void skip_space(Parser *ps) {
    while (*ps->p == ' ' || *ps->p == '\t' || *ps->p == '\r' || *ps->p == '\n') advance(ps, 1);
}

/* skip past the next occurrence of end; 0 if there is none */
static int skip_past(Parser *ps, const char *end) {
    const char *q = strstr(ps->p, end);
    if (!q) return 0;
    advance(ps, (size_t)(q - ps->p) + strlen(end));
    return 1;
}

static int is_name_char(char c) {
    return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '_' ||
           c == ':' || c == '-' || c == '.' || (unsigned char)c >= 0x80;
}

static char *read_name(Parser *ps) {
    const char *b = ps->p;
    while (is_name_char(*ps->p)) advance(ps, 1);
    if (ps->p == b) {
        fail(ps, "expected a name");
        return NULL;
    }
    char *n = malloc((size_t)(ps->p - b) + 1);
    if (!n) return NULL;
    memcpy(n, b, (size_t)(ps->p - b));
    n[ps->p - b] = '\0';
    return n;
}

/* append the UTF-8 encoding of code point c */
static size_t utf8(unsigned long c, char *out) {
    if (c < 0x80) { out[0] = (char)c; return 1; }
    if (c < 0x800) { out[0] = (char)(0xC0 | (c >> 6)); out[1] = (char)(0x80 | (c & 0x3F)); return 2; }
    if (c < 0x10000) {
        out[0] = (char)(0xE0 | (c >> 12)); out[1] = (char)(0x80 | ((c >> 6) & 0x3F));
        out[2] = (char)(0x80 | (c & 0x3F)); return 3;
    }
    out[0] = (char)(0xF0 | (c >> 18)); out[1] = (char)(0x80 | ((c >> 12) & 0x3F));
    out[2] = (char)(0x80 | ((c >> 6) & 0x3F)); out[3] = (char)(0x80 | (c & 0x3F)); return 4;
}

/* the attribute value up to the quote, entities decoded */
static char *read_value(Parser *ps, char quote) {
    const char *b = ps->p, *e = strchr(b, quote);
    if (!e) {
        fail(ps, "unterminated attribute value");
        return NULL;
    }
    char *v = malloc((size_t)(e - b) + 1), *o = v;
    if (!v) return NULL;
    while (ps->p < e) {
        if (*ps->p != '&') {
            *o++ = *ps->p;
            advance(ps, 1);
            continue;
        }
        const char *semi = memchr(ps->p, ';', (size_t)(e - ps->p));
        size_t n = semi ? (size_t)(semi - ps->p) + 1 : 0;
        if (n == 4 && !strncmp(ps->p, "&lt;", 4)) *o++ = '<';
        else if (n == 4 && !strncmp(ps->p, "&gt;", 4)) *o++ = '>';
        else if (n == 5 && !strncmp(ps->p, "&amp;", 5)) *o++ = '&';
        else if (n == 6 && !strncmp(ps->p, "&quot;", 6)) *o++ = '"';
        else if (n == 6 && !strncmp(ps->p, "&apos;", 6)) *o++ = '\'';
        else if (n > 3 && ps->p[1] == '#') {
            unsigned long c = ps->p[2] == 'x' ? strtoul(ps->p + 3, NULL, 16) : strtoul(ps->p + 2, NULL, 10);
            o += utf8(c, o); /* a reference is never shorter than its encoding */
        } else {
            fail(ps, "unknown entity in an attribute value");
            free(v);
            return NULL;
        }
        advance(ps, n);
    }
    *o = '\0';
    advance(ps, 1); /* the quote */
    return v;
}

static int push(void ***arr, size_t *n, void *item) {
    void **a = realloc(*arr, (*n + 1) * sizeof *a);
    if (!a) return 0;
    a[(*n)++] = item;
    *arr = a;
    return 1;
}

/* skip comments, processing instructions and text up to the next tag */
static int skip_misc(Parser *ps) {
    for (;;) {
        while (*ps->p && *ps->p != '<') advance(ps, 1);
        if (!*ps->p) return 1;
        if (!strncmp(ps->p, "<!--", 4)) {
            if (!skip_past(ps, "-->")) { fail(ps, "unterminated comment"); return 0; }
        } else if (!strncmp(ps->p, "<?", 2)) {
            if (!skip_past(ps, "?>")) { fail(ps, "unterminated processing instruction"); return 0; }
        } else if (!strncmp(ps->p, "<![CDATA[", 9)) {
            if (!skip_past(ps, "]]>")) { fail(ps, "unterminated CDATA section"); return 0; }
        } else if (!strncmp(ps->p, "<!", 2)) {
            fail(ps, "a DOCTYPE or entity declaration is not accepted in a model description");
            return 0;
        } else {
            return 1;
        }
    }
}

static XmlNode *parse_element(Parser *ps, int depth) {
    XmlNode *n;
    if (depth > 64) { fail(ps, "elements nested too deeply"); return NULL; }
    n = calloc(1, sizeof *n);
    if (!n) return NULL;
    n->line = ps->line;
    advance(ps, 1); /* '<' */
    if (!(n->name = read_name(ps))) goto error;
    for (;;) {
        skip_space(ps);
        if (*ps->p == '/' && ps->p[1] == '>') { advance(ps, 2); return n; }
        if (*ps->p == '>') { advance(ps, 1); break; }
        char *an = read_name(ps), *av;
        if (!an) goto error;
        skip_space(ps);
        if (*ps->p != '=') { free(an); fail(ps, "expected '=' after an attribute name"); goto error; }
        advance(ps, 1);
        skip_space(ps);
        if (*ps->p != '"' && *ps->p != '\'') { free(an); fail(ps, "expected a quoted attribute value"); goto error; }
        char q = *ps->p;
        advance(ps, 1);
        if (!(av = read_value(ps, q))) { free(an); goto error; }
        if (!push((void ***)&n->attr, &n->n_attr, an) || !push((void ***)&n->attr, &n->n_attr, av)) goto error;
    }
    for (;;) { /* children until the end tag */
        if (!skip_misc(ps)) goto error;
        if (!*ps->p) { fail(ps, "unexpected end of file: an element is not closed"); goto error; }
        if (ps->p[1] == '/') {
            advance(ps, 2);
            size_t len = strlen(n->name);
            if (strncmp(ps->p, n->name, len) != 0 || is_name_char(ps->p[len])) {
                fail(ps, "end tag does not match the start tag");
                goto error;
            }
            advance(ps, len);
            skip_space(ps);
            if (*ps->p != '>') { fail(ps, "expected '>'"); goto error; }
            advance(ps, 1);
            return n;
        }
        XmlNode *c = parse_element(ps, depth + 1);
        if (!c || !push((void ***)&n->child, &n->n_child, c)) { xml_free(c); goto error; }
    }
error:
    xml_free(n);
    return NULL;
}

XmlNode *xml_parse_file(const char *path, char *err, size_t err_size) {
    FILE *f = fopen(path, "rb");
    char *buf;
    long size;
    XmlNode *root = NULL;
    err[0] = '\0';
    if (!f) {
        snprintf(err, err_size, "%s: cannot be opened", path);
        return NULL;
    }
    fseek(f, 0, SEEK_END);
    size = ftell(f);
    fseek(f, 0, SEEK_SET);
    buf = malloc((size_t)size + 1);
    if (!buf || fread(buf, 1, (size_t)size, f) != (size_t)size) {
        snprintf(err, err_size, "%s: cannot be read", path);
        fclose(f);
        free(buf);
        return NULL;
    }
    fclose(f);
    buf[size] = '\0';
    Parser ps = { buf, buf, path, 1, err, err_size };
    if (!strncmp(ps.p, "\xEF\xBB\xBF", 3)) advance(&ps, 3); /* a UTF-8 byte order mark */
    if (skip_misc(&ps)) {
        if (!*ps.p) fail(&ps, "no root element");
        else root = parse_element(&ps, 0);
    }
    free(buf);
    return root;
}

void xml_free(XmlNode *n) {
    if (!n) return;
    free(n->name);
    for (size_t i = 0; i < n->n_attr; i++) free(n->attr[i]);
    free(n->attr);
    for (size_t i = 0; i < n->n_child; i++) xml_free(n->child[i]);
    free(n->child);
    free(n);
}

const char *xml_attr(const XmlNode *n, const char *name) {
    for (size_t i = 0; n && i + 1 < n->n_attr; i += 2)
        if (!strcmp(n->attr[i], name)) return n->attr[i + 1];
    return NULL;
}

const XmlNode *xml_child(const XmlNode *n, const char *name) {
    for (size_t i = 0; n && i < n->n_child; i++)
        if (!strcmp(n->child[i]->name, name)) return n->child[i];
    return NULL;
}

#include "json_mini.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef struct { const char *s; int err; } P;

static void ws(P *p) { while (*p->s == ' ' || *p->s == '\n' || *p->s == '\r' || *p->s == '\t') p->s++; }

static char *pstr(P *p)
{
    if (*p->s != '"') { p->err = 1; return NULL; }
    p->s++;
    const char *b = p->s;
    size_t n = 0;
    char *out = malloc(strlen(b) + 1);
    while (*p->s && *p->s != '"') {
        if (*p->s == '\\' && p->s[1]) p->s++;
        out[n++] = *p->s++;
    }
    if (*p->s != '"') { p->err = 1; free(out); return NULL; }
    p->s++;
    out[n] = 0;
    return out;
}

static jv_t *pval(P *p);

static jv_t *newv(jtype_t t) { jv_t *v = calloc(1, sizeof *v); v->type = t; return v; }

static jv_t *pval(P *p)
{
    ws(p);
    jv_t *v = NULL;
    if (*p->s == '{' || *p->s == '[') {
        int obj = *p->s == '{';
        v = newv(obj ? J_OBJ : J_ARR);
        p->s++;
        jv_t **tail = &v->child;
        ws(p);
        if (*p->s == (obj ? '}' : ']')) { p->s++; return v; }
        for (;;) {
            char *key = NULL;
            ws(p);
            if (obj) {
                key = pstr(p);
                ws(p);
                if (p->err || *p->s != ':') { p->err = 1; free(key); return v; }
                p->s++;
            }
            jv_t *c = pval(p);
            if (!c) { free(key); p->err = 1; return v; }
            c->key = key;
            *tail = c;
            tail = &c->next;
            ws(p);
            if (*p->s == ',') { p->s++; continue; }
            if (*p->s == (obj ? '}' : ']')) { p->s++; return v; }
            p->err = 1;
            return v;
        }
    }
    if (*p->s == '"') { v = newv(J_STR); v->str = pstr(p); return v; }
    if (!strncmp(p->s, "true", 4)) { v = newv(J_BOOL); v->num = 1; p->s += 4; return v; }
    if (!strncmp(p->s, "false", 5)) { v = newv(J_BOOL); p->s += 5; return v; }
    if (!strncmp(p->s, "null", 4)) { v = newv(J_NULL); p->s += 4; return v; }
    char *end;
    double d = strtod(p->s, &end);
    if (end == p->s) { p->err = 1; return NULL; }
    p->s = end;
    v = newv(J_NUM);
    v->num = d;
    return v;
}

jv_t *json_parse(const char *text)
{
    P p = {text, 0};
    jv_t *v = pval(&p);
    if (p.err) { json_free(v); return NULL; }
    return v;
}

void json_free(jv_t *v)
{
    while (v) {
        jv_t *n = v->next;
        json_free(v->child);
        free(v->str);
        free(v->key);
        free(v);
        v = n;
    }
}

jv_t *json_get(const jv_t *obj, const char *key)
{
    if (!obj || obj->type != J_OBJ) return NULL;
    for (jv_t *c = obj->child; c; c = c->next)
        if (c->key && !strcmp(c->key, key)) return c;
    return NULL;
}

size_t json_len(const jv_t *arr)
{
    size_t n = 0;
    for (jv_t *c = arr ? arr->child : NULL; c; c = c->next) n++;
    return n;
}

jv_t *json_at(const jv_t *arr, size_t i)
{
    jv_t *c = arr ? arr->child : NULL;
    while (c && i--) c = c->next;
    return c;
}

char *read_file(const char *path)
{
    FILE *f = fopen(path, "rb");
    if (!f) return NULL;
    fseek(f, 0, SEEK_END);
    long n = ftell(f);
    fseek(f, 0, SEEK_SET);
    char *b = malloc((size_t)n + 1);
    size_t got = fread(b, 1, (size_t)n, f);
    b[got] = 0;
    fclose(f);
    return b;
}

/*
 * detect: find a model in a stereo pair through libgrab_ffi.a, printing the JSON `grab detect`
 * prints (same keys, same numbers, byte for byte; only the timings differ).
 *
 *   detect --model M.model --calib C.json --left L.pgm --right R.pgm [--threshold 0.35]
 *          [--min-contrast 0.5]
 *
 * Build (see ffi/README.md):
 *   cc -std=c11 -O2 -I ffi/include ffi/examples/detect.c target/release/libgrab_ffi.a \
 *      -lm -lpthread -ldl -o detect
 *
 * The model must be a blob (`grab model build MESH.obj --out M.model`); images binary PGM (P5,
 * 8 bit); the calibration the contract's JSON. Everything this program allocates it frees.
 */
#define _POSIX_C_SOURCE 200809L
#include <ctype.h>
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "grab.h"

/* ---------------------------------------------------------------- small helpers */

static double now_us(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec * 1e6 + (double)ts.tv_nsec * 1e-3;
}

static int fail(const char *what, const char *detail) {
    fprintf(stderr, "detect: %s%s%s\n", what, detail ? ": " : "", detail ? detail : "");
    return 1;
}

/* The whole file in a malloc'd buffer (NUL-terminated, not counted in *len). */
static unsigned char *read_file(const char *path, size_t *len) {
    FILE *f = fopen(path, "rb");
    if (!f) return NULL;
    size_t cap = 1 << 16, n = 0;
    unsigned char *buf = malloc(cap + 1);
    while (buf) {
        size_t got = fread(buf + n, 1, cap - n, f);
        n += got;
        if (n < cap) break;
        unsigned char *bigger = realloc(buf, 2 * cap + 1);
        if (!bigger) { free(buf); buf = NULL; break; }
        buf = bigger;
        cap *= 2;
    }
    int err = ferror(f);
    fclose(f);
    if (!buf) return NULL;
    if (err) { free(buf); return NULL; }
    buf[n] = 0;
    *len = n;
    return buf;
}

/* ---------------------------------------------------------------- PGM (P5, 8 bit) */

typedef struct { unsigned char *pixels; uint32_t width, height; } Gray;

static const unsigned char *pgm_skip(const unsigned char *p, const unsigned char *end) {
    for (;;) {
        while (p < end && isspace(*p)) p++;
        if (p < end && *p == '#') { while (p < end && *p != '\n') p++; continue; }
        return p;
    }
}

static int pgm_number(const unsigned char **p, const unsigned char *end, unsigned long *v) {
    *p = pgm_skip(*p, end);
    if (*p >= end || !isdigit(**p)) return 0;
    unsigned long x = 0;
    while (*p < end && isdigit(**p)) {
        x = x * 10 + (unsigned long)(**p - '0');
        if (x > 1000000) return 0;
        (*p)++;
    }
    *v = x;
    return 1;
}

/* 0 on success; the pixels are malloc'd (the caller frees them). */
static int read_pgm(const char *path, Gray *out) {
    size_t len = 0;
    unsigned char *buf = read_file(path, &len);
    if (!buf) return fail("cannot read", path);
    const unsigned char *p = buf, *end = buf + len;
    unsigned long w, h, maxval;
    int ok = len >= 2 && p[0] == 'P' && p[1] == '5';
    p += 2;
    ok = ok && pgm_number(&p, end, &w) && pgm_number(&p, end, &h) && pgm_number(&p, end, &maxval);
    ok = ok && p < end && isspace(*p) && w > 0 && h > 0 && maxval > 0 && maxval < 256;
    p++;
    ok = ok && (size_t)(end - p) >= (size_t)w * h;
    if (!ok) { free(buf); return fail("not a binary 8-bit PGM (P5)", path); }
    out->pixels = malloc((size_t)w * h);
    if (!out->pixels) { free(buf); return fail("out of memory", NULL); }
    memcpy(out->pixels, p, (size_t)w * h);
    out->width = (uint32_t)w;
    out->height = (uint32_t)h;
    free(buf);
    return 0;
}

/* ---------------------------------------------------------------- a small JSON reader */

enum { J_NULL, J_BOOL, J_NUM, J_STR, J_ARR, J_OBJ };

typedef struct Json {
    int type;
    double num;
    char *str;          /* J_STR */
    struct Json *items; /* J_ARR, J_OBJ: n values */
    char **keys;        /* J_OBJ: n keys */
    size_t n;
} Json;

static void json_free(Json *v) {
    if (v->type == J_STR) free(v->str);
    if (v->type == J_ARR || v->type == J_OBJ) {
        for (size_t i = 0; i < v->n; i++) {
            json_free(&v->items[i]);
            if (v->keys) free(v->keys[i]);
        }
        free(v->items);
        free(v->keys);
    }
    memset(v, 0, sizeof *v);
}

static const char *jws(const char *s) { while (*s == ' ' || *s == '\t' || *s == '\n' || *s == '\r') s++; return s; }

static const char *json_parse(const char *s, Json *v, int depth);

static const char *json_string(const char *s, char **out) {
    /* s at the opening quote. Escapes are kept simple: \" \\ \/ \b \f \n \r \t, \uXXXX as '?'. */
    size_t cap = 16, n = 0;
    char *b = malloc(cap);
    if (!b) return NULL;
    for (s++; *s && *s != '"'; s++) {
        char c = *s;
        if (c == '\\') {
            s++;
            switch (*s) {
            case '"': case '\\': case '/': c = *s; break;
            case 'b': c = '\b'; break;
            case 'f': c = '\f'; break;
            case 'n': c = '\n'; break;
            case 'r': c = '\r'; break;
            case 't': c = '\t'; break;
            case 'u':
                for (int k = 0; k < 4; k++) if (!isxdigit((unsigned char)*++s)) { free(b); return NULL; }
                c = '?';
                break;
            default: free(b); return NULL;
            }
        }
        if (n + 1 >= cap) {
            char *bigger = realloc(b, cap *= 2);
            if (!bigger) { free(b); return NULL; }
            b = bigger;
        }
        b[n++] = c;
    }
    if (*s != '"') { free(b); return NULL; }
    b[n] = 0;
    *out = b;
    return s + 1;
}

static const char *json_list(const char *s, Json *v, int depth, int object) {
    size_t cap = 0;
    v->type = object ? J_OBJ : J_ARR;
    s = jws(s + 1);
    if (*s == (object ? '}' : ']')) return s + 1;
    for (;;) {
        if (v->n == cap) {
            cap = cap ? 2 * cap : 4;
            Json *items = realloc(v->items, cap * sizeof *items);
            if (!items) return NULL;
            v->items = items;
            if (object) {
                char **keys = realloc(v->keys, cap * sizeof *keys);
                if (!keys) return NULL;
                v->keys = keys;
            }
        }
        memset(&v->items[v->n], 0, sizeof v->items[0]);
        if (object) {
            s = jws(s);
            v->keys[v->n] = NULL;
            if (*s != '"') return NULL;
            /* Count the entry before anything can fail, so that json_free frees it. */
            v->n++;
            s = json_string(s, &v->keys[v->n - 1]);
            if (!s) return NULL;
            s = jws(s);
            if (*s++ != ':') return NULL;
            s = json_parse(s, &v->items[v->n - 1], depth + 1);
        } else {
            v->n++;
            s = json_parse(s, &v->items[v->n - 1], depth + 1);
        }
        if (!s) return NULL;
        s = jws(s);
        if (*s == ',') { s++; continue; }
        if (*s == (object ? '}' : ']')) return s + 1;
        return NULL;
    }
}

static const char *json_parse(const char *s, Json *v, int depth) {
    memset(v, 0, sizeof *v);
    if (depth > 64) return NULL;
    s = jws(s);
    if (*s == '{' || *s == '[') return json_list(s, v, depth, *s == '{');
    if (*s == '"') { v->type = J_STR; return json_string(s, &v->str); }
    if (!strncmp(s, "true", 4)) { v->type = J_BOOL; v->num = 1; return s + 4; }
    if (!strncmp(s, "false", 5)) { v->type = J_BOOL; return s + 5; }
    if (!strncmp(s, "null", 4)) { v->type = J_NULL; return s + 4; }
    char *end;
    errno = 0;
    v->num = strtod(s, &end); /* correctly rounded, as serde_json's reading of these files */
    if (end == s || errno == ERANGE) return NULL;
    v->type = J_NUM;
    return end;
}

static const Json *json_get(const Json *o, const char *key) {
    if (!o || o->type != J_OBJ) return NULL;
    for (size_t i = 0; i < o->n; i++) if (!strcmp(o->keys[i], key)) return &o->items[i];
    return NULL;
}

static int json_num(const Json *o, const char *key, double *x) {
    const Json *v = json_get(o, key);
    if (!v || v->type != J_NUM) return 0;
    *x = v->num;
    return 1;
}

static int json_vec3(const Json *v, float out[3]) {
    if (!v || v->type != J_ARR || v->n != 3) return 0;
    for (int i = 0; i < 3; i++) {
        if (v->items[i].type != J_NUM) return 0;
        out[i] = (float)v->items[i].num;
    }
    return 1;
}

/* The calibration of the contract (DESIGN.md): as grab_cli::formats::calib reads it. */
static int read_calibration(const char *path, GrabStereoRig *rig) {
    size_t len = 0;
    unsigned char *text = read_file(path, &len);
    if (!text) return fail("cannot read", path);
    Json root;
    const char *rest = json_parse((const char *)text, &root, 0);
    int ok = rest && *jws(rest) == 0 && root.type == J_OBJ;
    double w = 0, h = 0, fx, fy, cx, cy;
    ok = ok && json_num(&root, "width", &w) && json_num(&root, "height", &h);
    ok = ok && w == floor(w) && h == floor(h) && w >= 1 && w <= 65535 && h >= 1 && h <= 65535;
    ok = ok && json_num(&root, "fx", &fx) && json_num(&root, "fy", &fy);
    ok = ok && json_num(&root, "cx", &cx) && json_num(&root, "cy", &cy);
    if (ok) {
        GrabIntrinsics k = {(uint32_t)w, (uint32_t)h, (float)fx, (float)fy, (float)cx, (float)cy};
        rig->left = rig->right = k;
        const Json *r = json_get(&root, "right");
        if (r && r->type == J_OBJ) {
            ok = json_num(r, "fx", &fx) && json_num(r, "fy", &fy) && json_num(r, "cx", &cx) &&
                 json_num(r, "cy", &cy);
            rig->right.fx = (float)fx; rig->right.fy = (float)fy;
            rig->right.cx = (float)cx; rig->right.cy = (float)cy;
        } else if (r && r->type != J_NULL) {
            ok = 0;
        }
    }
    const Json *rfl = json_get(&root, "right_from_left");
    const Json *rot = json_get(rfl, "rotation");
    ok = ok && rot && rot->type == J_ARR && rot->n == 3;
    for (int i = 0; ok && i < 3; i++) ok = json_vec3(&rot->items[i], &rig->right_from_left.rotation[3 * i]);
    ok = ok && json_vec3(json_get(rfl, "translation"), rig->right_from_left.translation);
    ok = ok && json_vec3(json_get(&root, "up_in_left"), rig->up_in_left);
    json_free(&root);
    free(text);
    return ok ? 0 : fail("not a valid calibration", path);
}

/* ---------------------------------------------------------------- numbers as serde_json writes them */

/* serde_json writes a float (an f32 widened to f64) as the shortest decimal that reads back to
 * the same double: fixed notation for decimal exponents -5..=15 ("0.001234", "12.5", "3.0"),
 * otherwise "1.5e-7" / "1e+16". Printed here the same way: the shortest %.*e that round-trips. */
static void put_num(FILE *f, double d) {
    if (!isfinite(d)) { fputs("null", f); return; }
    if (d == 0) { fputs(signbit(d) ? "-0.0" : "0.0", f); return; }
    char buf[48];
    for (int p = 1; p <= 17; p++) {
        snprintf(buf, sizeof buf, "%.*e", p - 1, d);
        if (strtod(buf, NULL) == d) break;
    }
    const char *s = buf;
    if (*s == '-') { fputc('-', f); s++; }
    char digits[24];
    int n = 0;
    for (; *s && *s != 'e'; s++) if (isdigit((unsigned char)*s)) digits[n++] = *s;
    int e = atoi(s + 1);
    while (n > 1 && digits[n - 1] == '0') n--;
    if (e >= -5 && e <= 15) {
        if (n - 1 <= e) {
            fwrite(digits, 1, (size_t)n, f);
            for (int i = 0; i < e - (n - 1); i++) fputc('0', f);
            fputs(".0", f);
        } else if (e >= 0) {
            fwrite(digits, 1, (size_t)e + 1, f);
            fputc('.', f);
            fwrite(digits + e + 1, 1, (size_t)(n - e - 1), f);
        } else {
            fputs("0.", f);
            for (int i = 0; i < -e - 1; i++) fputc('0', f);
            fwrite(digits, 1, (size_t)n, f);
        }
    } else {
        fputc(digits[0], f);
        if (n > 1) { fputc('.', f); fwrite(digits + 1, 1, (size_t)(n - 1), f); }
        fprintf(f, "e%c%d", e < 0 ? '-' : '+', e < 0 ? -e : e);
    }
}

static void put_vec3(FILE *f, const float *v) {
    fputc('[', f);
    for (int i = 0; i < 3; i++) { if (i) fputc(',', f); put_num(f, (double)v[i]); }
    fputc(']', f);
}

/* ---------------------------------------------------------------- main */

static GrabImage image_of(const Gray *g, uint64_t time_us) {
    GrabImage im;
    memset(&im, 0, sizeof im);
    im.data = g->pixels;
    im.len = (size_t)g->width * g->height;
    im.width = g->width;
    im.height = g->height;
    im.stride = g->width;
    im.time_us = time_us;
    return im;
}

int main(int argc, char **argv) {
    const char *model_path = NULL, *calib_path = NULL, *left_path = NULL, *right_path = NULL;
    double threshold = 0.35, min_contrast = 0.5;
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i], *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (!strcmp(a, "--help") || !strcmp(a, "-h")) {
            printf("usage: detect --model M.model --calib C.json --left L.pgm --right R.pgm "
                   "[--threshold 0.35] [--min-contrast 0.5]\n");
            return 0;
        }
        if (!v) return fail("missing value after", a);
        if (!strcmp(a, "--model")) model_path = v;
        else if (!strcmp(a, "--calib")) calib_path = v;
        else if (!strcmp(a, "--left")) left_path = v;
        else if (!strcmp(a, "--right")) right_path = v;
        else if (!strcmp(a, "--threshold")) threshold = strtod(v, NULL);
        else if (!strcmp(a, "--min-contrast")) min_contrast = strtod(v, NULL);
        else return fail("unknown argument", a);
        i++;
    }
    if (!model_path || !calib_path || !left_path || !right_path)
        return fail("usage: detect --model M.model --calib C.json --left L.pgm --right R.pgm", NULL);
    if (grab_abi_version() != GRAB_ABI_VERSION) return fail("the library does not match grab.h", NULL);

    int rc = 1;
    unsigned char *model = NULL;
    void *storage = NULL;
    Gray left = {0}, right = {0};
    GrabStereoRig rig;
    memset(&rig, 0, sizeof rig);

    /* "model" times what grab detect's does: reading the blob and checking it (init). */
    double t0 = now_us();
    size_t model_len = 0;
    model = read_file(model_path, &model_len);
    if (!model) { fail("cannot read", model_path); goto done; }
    double t_model = now_us() - t0;
    if (read_calibration(calib_path, &rig)) goto done;
    if (read_pgm(left_path, &left) || read_pgm(right_path, &right)) goto done;
    const Gray *imgs[2] = {&left, &right};
    const char *names[2] = {left_path, right_path};
    for (int i = 0; i < 2; i++) {
        if (imgs[i]->width != rig.left.width || imgs[i]->height != rig.left.height) {
            fprintf(stderr, "detect: %s is %ux%u, the calibration says %ux%u\n", names[i],
                    (unsigned)imgs[i]->width, (unsigned)imgs[i]->height,
                    (unsigned)rig.left.width, (unsigned)rig.left.height);
            goto done;
        }
    }

    /* The detector's storage: size and alignment from the library; the model stays ours. */
    size_t size = 0, align = grab_detector_storage_align();
    GrabStatus s = grab_detector_storage_size(rig.left.width, rig.left.height, &size);
    if (s != GRAB_OK) { fail("grab_detector_storage_size", grab_status_name(s)); goto done; }
    storage = aligned_alloc(align, (size + align - 1) / align * align);
    if (!storage) { fail("out of memory", NULL); goto done; }
    GrabDetector *det = NULL;
    double t_init = now_us();
    s = grab_detector_init(storage, size, model, model_len, rig.left.width, rig.left.height, &det);
    if (s != GRAB_OK) { fail(model_path, grab_status_name(s)); goto done; }
    t_model += now_us() - t_init;

    GrabStereoPair pair = {image_of(&left, 0), image_of(&right, 0)};
    double t1 = now_us();
    s = grab_detector_set_pair(det, &pair);
    double t_cns = now_us() - t1;
    if (s != GRAB_OK) { fail("grab_detector_set_pair", grab_status_name(s)); goto done; }
    GrabDetection d;
    double t2 = now_us();
    s = grab_detector_search(det, &rig, &d);
    double t_search = now_us() - t2;
    if (s != GRAB_OK) { fail("grab_detector_search", grab_status_name(s)); goto done; }

    /* The JSON of `grab detect` (serde_json: keys sorted, numbers as above). */
    printf("{\"blocks\":%u,\"contrast\":", (unsigned)d.blocks);
    put_num(stdout, (double)d.contrast);
    printf(",\"found\":%s,\"model_in_left\":{\"rotation\":[",
           d.response >= (float)threshold && d.contrast >= (float)min_contrast ? "true" : "false");
    for (int r = 0; r < 3; r++) { if (r) putchar(','); put_vec3(stdout, &d.model_in_left.rotation[3 * r]); }
    fputs("],\"translation\":", stdout);
    put_vec3(stdout, d.model_in_left.translation);
    fputs("},\"response\":", stdout);
    put_num(stdout, (double)d.response);
    fputs(",\"timings_us\":{\"cns_both\":", stdout);
    put_num(stdout, t_cns);
    fputs(",\"model\":", stdout);
    put_num(stdout, t_model);
    fputs(",\"search_and_refine\":", stdout);
    put_num(stdout, t_search);
    printf("},\"turn_known\":%s}\n", d.turn_known ? "true" : "false");
    rc = 0;

done:
    free(storage);
    free(model);
    free(left.pixels);
    free(right.pixels);
    return rc;
}

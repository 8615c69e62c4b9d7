/* The FMU checks its own code before it loads any of it (included by tmr_fmi2_shim.c).
 *
 * A file of the extracted FMU that was cut short or replaced (a copy interrupted, a disk that
 * filled) crashes the host that maps it: a shared library truncated past its headers gives
 * SIGBUS when the dynamic loader touches the missing pages.  The build records the SHA-256 of
 * every entry in resources/tmr_checksums.txt ("<hex>  <entry name>" per line, as sha256sum
 * writes them); before the core is loaded, every recorded entry that is code - a shared library
 * (.so) or a Python module (.py) - is hashed and compared.  A file that is missing or differs
 * fails fmi2Instantiate (fmi3Instantiate...) with one log line naming it.  The model
 * description and the other data files are not checked: a host may rewrite them (renaming
 * ports, say), and they are read, not mapped and run.  An FMU without the record (none of this
 * project's builds) is not checked.  The check runs once per process for each FMU library.
 *
 * SHA-256 is FIPS 180-4's, written here from the standard. */
#include <stdint.h>

typedef struct {
    uint32_t h[8];
    uint64_t length; /* bytes hashed so far */
    unsigned char block[64];
    size_t used;
} Sha256;

static const uint32_t SHA256_K[64] = {
    0x428a2f98, 0x71374491, 0xb5c0fbcf, 0xe9b5dba5, 0x3956c25b, 0x59f111f1, 0x923f82a4,
    0xab1c5ed5, 0xd807aa98, 0x12835b01, 0x243185be, 0x550c7dc3, 0x72be5d74, 0x80deb1fe,
    0x9bdc06a7, 0xc19bf174, 0xe49b69c1, 0xefbe4786, 0x0fc19dc6, 0x240ca1cc, 0x2de92c6f,
    0x4a7484aa, 0x5cb0a9dc, 0x76f988da, 0x983e5152, 0xa831c66d, 0xb00327c8, 0xbf597fc7,
    0xc6e00bf3, 0xd5a79147, 0x06ca6351, 0x14292967, 0x27b70a85, 0x2e1b2138, 0x4d2c6dfc,
    0x53380d13, 0x650a7354, 0x766a0abb, 0x81c2c92e, 0x92722c85, 0xa2bfe8a1, 0xa81a664b,
    0xc24b8b70, 0xc76c51a3, 0xd192e819, 0xd6990624, 0xf40e3585, 0x106aa070, 0x19a4c116,
    0x1e376c08, 0x2748774c, 0x34b0bcb5, 0x391c0cb3, 0x4ed8aa4a, 0x5b9cca4f, 0x682e6ff3,
    0x748f82ee, 0x78a5636f, 0x84c87814, 0x8cc70208, 0x90befffa, 0xa4506ceb, 0xbef9a3f7,
    0xc67178f2};

static uint32_t rotr(uint32_t x, int n) { return (x >> n) | (x << (32 - n)); }

static void sha256_block(Sha256 *s, const unsigned char *p)
{
    uint32_t w[64];
    for (int i = 0; i < 16; i++)
        w[i] = (uint32_t)p[4 * i] << 24 | (uint32_t)p[4 * i + 1] << 16 |
               (uint32_t)p[4 * i + 2] << 8 | p[4 * i + 3];
    for (int i = 16; i < 64; i++) {
        uint32_t s0 = rotr(w[i - 15], 7) ^ rotr(w[i - 15], 18) ^ (w[i - 15] >> 3);
        uint32_t s1 = rotr(w[i - 2], 17) ^ rotr(w[i - 2], 19) ^ (w[i - 2] >> 10);
        w[i] = w[i - 16] + s0 + w[i - 7] + s1;
    }
    uint32_t a = s->h[0], b = s->h[1], c = s->h[2], d = s->h[3];
    uint32_t e = s->h[4], f = s->h[5], g = s->h[6], h = s->h[7];
    for (int i = 0; i < 64; i++) {
        uint32_t t1 = h + (rotr(e, 6) ^ rotr(e, 11) ^ rotr(e, 25)) + ((e & f) ^ (~e & g)) +
                      SHA256_K[i] + w[i];
        uint32_t t2 = (rotr(a, 2) ^ rotr(a, 13) ^ rotr(a, 22)) + ((a & b) ^ (a & c) ^ (b & c));
        h = g;
        g = f;
        f = e;
        e = d + t1;
        d = c;
        c = b;
        b = a;
        a = t1 + t2;
    }
    s->h[0] += a, s->h[1] += b, s->h[2] += c, s->h[3] += d;
    s->h[4] += e, s->h[5] += f, s->h[6] += g, s->h[7] += h;
}

static void sha256_init(Sha256 *s)
{
    static const uint32_t h0[8] = {0x6a09e667, 0xbb67ae85, 0x3c6ef372, 0xa54ff53a,
                                   0x510e527f, 0x9b05688c, 0x1f83d9ab, 0x5be0cd19};
    memcpy(s->h, h0, sizeof h0);
    s->length = 0;
    s->used = 0;
}

static void sha256_add(Sha256 *s, const unsigned char *p, size_t n)
{
    s->length += n;
    while (n) {
        if (s->used == 0 && n >= 64) {
            sha256_block(s, p);
            p += 64, n -= 64;
            continue;
        }
        size_t take = 64 - s->used < n ? 64 - s->used : n;
        memcpy(s->block + s->used, p, take);
        s->used += take, p += take, n -= take;
        if (s->used == 64) {
            sha256_block(s, s->block);
            s->used = 0;
        }
    }
}

/* The digest as 64 lower-case hex digits and a NUL. */
static void sha256_hex(Sha256 *s, char out[65])
{
    uint64_t bits = s->length * 8;
    unsigned char pad[72] = {0x80};
    size_t n = (s->used < 56 ? 56 : 120) - s->used;
    for (int i = 0; i < 8; i++)
        pad[n + i] = (unsigned char)(bits >> (56 - 8 * i));
    sha256_add(s, pad, n + 8);
    for (int i = 0; i < 8; i++)
        snprintf(out + 8 * i, 9, "%08x", s->h[i]);
}

/* SHA-256 of the file at `path` into `out`; 0 if it cannot be read. */
static int sha256_file(const char *path, char out[65])
{
    FILE *f = fopen(path, "rb");
    if (!f)
        return 0;
    Sha256 s;
    sha256_init(&s);
    unsigned char buf[1 << 16];
    size_t n;
    while ((n = fread(buf, 1, sizeof buf, f)) > 0)
        sha256_add(&s, buf, n);
    int ok = !ferror(f);
    fclose(f);
    if (ok)
        sha256_hex(&s, out);
    return ok;
}

static int is_code(const char *name)
{
    size_t n = strlen(name);
    return (n > 3 && strcmp(name + n - 3, ".so") == 0) ||
           (n > 3 && strcmp(name + n - 3, ".py") == 0);
}

/* Checks the recorded code files of the FMU whose library lies in `dir` (binaries/<platform>,
 * two levels below the FMU's root); 1 if they are whole (or there is no record), else 0 with
 * the reason in `msg`. */
static int own_files_whole(const char *dir, Text *msg)
{
    char root[PATH_MAX], record[PATH_MAX + 64], path[2 * PATH_MAX], line[PATH_MAX + 80];
    put(root, sizeof root, "%s/../..", dir);
    put(record, sizeof record, "%s/resources/tmr_checksums.txt", root);
    FILE *f = fopen(record, "r");
    if (!f)
        return 1; /* not one of this project's builds, or built before the record */
    int ok = 1;
    while (ok && fgets(line, sizeof line, f)) {
        line[strcspn(line, "\r\n")] = '\0';
        char *name = strstr(line, "  ");
        if (!name || name - line != 64 || !is_code(name + 2))
            continue;
        *name = '\0';
        name += 2;
        char digest[65];
        put(path, sizeof path, "%s/%s", root, name);
        if (!is_file(path)) {
            text_add(msg, "the FMU's file %s is missing (its extracted folder is incomplete): "
                     "extract the FMU again, or rebuild it (tmr-cosim build)", name);
            ok = 0;
        } else if (!sha256_file(path, digest) || strcmp(digest, line) != 0) {
            text_add(msg, "the FMU's file %s is damaged (its SHA-256 is not the one its build "
                     "recorded in resources/tmr_checksums.txt; cut short or replaced): extract "
                     "the FMU again, or rebuild it (tmr-cosim build)", name);
            ok = 0;
        }
    }
    fclose(f);
    return ok;
}

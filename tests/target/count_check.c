/* Calibration image for the bench's instruction counter: exactly 100 NOPs
 * between the markers, so the count must be 100 plus the marker overhead
 * (bench_begin's return and the call of bench_end: 2 instructions). */
__attribute__((noinline)) void bench_begin(void) { __asm__ volatile("" ::: "memory"); }
__attribute__((noinline)) void bench_end(void) { __asm__ volatile("" ::: "memory"); }

int main(void)
{
    bench_begin();
    __asm__ volatile(".rept 100\n\tnop\n\t.endr" ::: "memory");
    bench_end();
    bench_begin();
    __asm__ volatile(".rept 7\n\tnop\n\t.endr" ::: "memory");
    bench_end();
    return 0;
}

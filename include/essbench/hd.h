/* ESS_HD marks small inline functions that both the C core/OpenMP backend and
 * the CUDA kernels compile, so the two backends share one definition of the
 * camera, the sample lattice and the classification rule. */
#ifndef ESSBENCH_HD_H
#define ESSBENCH_HD_H

#if defined(__CUDACC__)
#define ESS_HD __host__ __device__ __forceinline__
#else
#define ESS_HD static inline
#endif

/* Full unrolling of a loop of a trip count known at compile time, in CUDA
 * device code (gcc has no such pragma for C; the host loops stay as they
 * are). */
#if defined(__CUDA_ARCH__)
#define ESS_UNROLL _Pragma("unroll")
#else
#define ESS_UNROLL
#endif

#endif

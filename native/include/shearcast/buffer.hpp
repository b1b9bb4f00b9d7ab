// SPDX-License-Identifier: BSD-3-Clause
// Per-voxel storage that is not value-initialized.
//
// A std::vector<T>(n) zero-fills its n elements on one thread before anything is written:
// for the fields built once per volume (the ray caster's gradients, the shear-warp's normals;
// hundreds of MB on a 512^3 volume) that is a serial pass over fresh memory, where every page
// faults on first touch. Here the first write to a page is the builder's own, in parallel.
// No transparent huge pages are asked for: on this project's 2-core VM they made the first
// touch of these fields cost 1.5-3 s of system time for 628 MB (the kernel compacting and
// clearing 2 MiB pages) against 0.4-1 s on 4 KiB pages, with no measurable gain per frame
// (docs/benchmarks.md, "First frame").
#pragma once

#include <cstddef>
#include <memory>

namespace shearcast {

template <typename T>
class VoxelBuffer {
  public:
    // Room for n elements with indeterminate values: every element must be written before
    // it is read.
    void allocate(std::size_t n) {
        data_.reset(new T[n]);
        size_ = n;
    }
    T* data() { return data_.get(); }
    const T* data() const { return data_.get(); }
    std::size_t size() const { return size_; }
    T& operator[](std::size_t i) { return data_[i]; }
    const T& operator[](std::size_t i) const { return data_[i]; }
    // Give up ownership: the caller deletes the array with delete[] (e.g. a numpy array's
    // capsule, so a volume built here reaches Python without a copy).
    T* release() {
        size_ = 0;
        return data_.release();
    }

  private:
    std::unique_ptr<T[]> data_;
    std::size_t size_ = 0;
};

}  // namespace shearcast

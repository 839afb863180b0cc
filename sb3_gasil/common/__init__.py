"""What every other part of the package stands on and that imports nothing of it: argument checks, atomic files,
non-finite guards, observation helpers and spaces, episode rollouts, the heap and Vulkan settings, small types."""

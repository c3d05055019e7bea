temperature: 0.7
